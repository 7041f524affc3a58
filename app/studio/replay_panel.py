"""Replay controls: play / pause, step one scan, speed, loop, the timeline, and the clock readout.

Under the slider, the diagnostics strip: one cell per second of log (binned past STRIP_CELLS), green / amber /
red by the seed's level at that second (`Session.diagnostic_timeline()`, computed as the replay passed it; grey
not yet replayed), and a button per WARN / ERROR stretch that seeks to its start.
"""

from __future__ import annotations

import math

from app.studio.frame import Frame
from app.studio.panel import Panel
from app.studio.replay import AS_FAST_AS_POSSIBLE
from prism_loc.diagnostics import LEVELS, segments

# Speed choices (x real time); "max" replays as fast as the filter goes.
SPEEDS = {"0.1x": 0.1, "0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0, "10x": 10.0, "20x": 20.0}
MAX_SPEED_LABEL = "as fast as possible"
TIMELINE_STEP_S = 0.05
STRIP_CELLS = 120  # cells of the diagnostics strip at most; a longer log puts several seconds in one cell
STRIP_COLORS = {"OK": "#2e9d4e", "WARN": "#f0a020", "ERROR": "#d93025"}
UNSEEN_COLOR = "#c8ccd4"  # a second the replay has not passed yet
MAX_JUMPS = 6  # WARN / ERROR stretches offered as seek buttons (the first ones)
NO_JUMP = "none"


def format_clock(seconds: float) -> str:
    """m:ss.s for a duration or an offset from the log's start."""
    seconds = max(float(seconds), 0.0)
    minutes, rest = divmod(seconds, 60.0)
    return f"{int(minutes)}:{rest:04.1f}"


def speed_from_label(label: str) -> float:
    return AS_FAST_AS_POSSIBLE if label == MAX_SPEED_LABEL else SPEEDS[label]


def label_from_speed(speed: float) -> str | None:
    if math.isinf(speed):
        return MAX_SPEED_LABEL
    return next((label for label, value in SPEEDS.items() if value == speed), None)


def strip_cells(levels: list[tuple[float, str]], start: float, duration: float, cells: int = STRIP_CELLS) -> list:
    """The worst level per cell (None: no tick there yet); a cell spans ceil(seconds / cells) s of log."""
    seconds = int(math.floor(max(duration, 0.0))) + 1
    per_cell = max(1, math.ceil(seconds / cells))
    out: list[str | None] = [None] * math.ceil(seconds / per_cell)
    for t, level in levels:
        i = min(int(math.floor((t - start) + 1e-6)) // per_cell, len(out) - 1)
        if i >= 0 and (out[i] is None or LEVELS.index(level) > LEVELS.index(out[i])):
            out[i] = level
    return out


def strip_markdown(cells: list) -> str:
    """A row of coloured blocks, one span per run of equal cells."""
    runs: list[list] = []
    for level in cells:
        if runs and runs[-1][0] == level:
            runs[-1][1] += 1
        else:
            runs.append([level, 1])
    blocks = "".join(
        f"<span style='color:{STRIP_COLORS.get(level, UNSEEN_COLOR)}'>{'█' * n}</span>" for level, n in runs
    )
    return f"<span style='font-size:0.6em;letter-spacing:-0.05em'>{blocks}</span>"


def jump_targets(levels: list[tuple[float, str]], start: float) -> dict[str, float]:
    """Button label -> log time to seek to, for the first MAX_JUMPS WARN / ERROR stretches."""
    jumps: dict[str, float] = {}
    for first, last, level in segments(levels)[:MAX_JUMPS]:
        a, b = first - start, last - start
        jumps[f"{level} {a:.0f} s" if b - a < 0.5 else f"{level} {a:.0f}-{b:.0f} s"] = first
    return jumps


class ReplayPanel(Panel):
    title = "Replay"
    modes = ("replay",)  # live: the Live panel instead

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title):
            self.clock = gui.add_markdown("**t** 0:00.0 / 0:00.0")
            self.play = gui.add_button("Play", icon="player-play", hint="Start or pause the replay")
            self.step = gui.add_button("Step one scan", icon="player-track-next", hint="Replay up to the next scan")
            self.speed = gui.add_dropdown(
                "Speed", (*SPEEDS, MAX_SPEED_LABEL), initial_value="1x", hint="Replay speed, x real time"
            )
            self.loop = gui.add_checkbox("Loop", False, hint="Start again from the beginning at the end of the log")
            self.timeline = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=TIMELINE_STEP_S, initial_value=0.0,
                hint="Drag to seek; resumes from the nearest filter snapshot, same result as a full replay",
            )  # fmt: skip
            self.strip = gui.add_markdown(strip_markdown([]))
            self.jumps = gui.add_button_group(
                "Diagnostics", (NO_JUMP,), visible=False, hint="Seek to where the level was WARN or ERROR"
            )
        self.play.on_click(self.callback(self._on_play))
        self.step.on_click(self.callback(self._on_step))
        self.speed.on_update(self.callback(self._on_speed))
        self.loop.on_update(self.callback(self._on_loop))
        self.timeline.on_update(self.callback(self._on_timeline))
        self.jumps.on_click(self.callback(self._on_jump))
        self._jumps: dict[str, float] = {}
        self._strip_key: tuple = ()
        self._start = 0.0
        self._done = False

    def _on_play(self, _event) -> None:
        controller = self.studio.controller
        if not controller.playing and self._done:
            controller.seek(self._start)  # Play at the end of the log plays it again, as media players do
            self._done = False
        controller.playing = not controller.playing

    def _on_step(self, _event) -> None:
        self.studio.controller.playing = False
        self.studio.step_scan()

    def _on_speed(self, _event) -> None:
        self.studio.controller.speed = speed_from_label(self.speed.value)

    def _on_loop(self, _event) -> None:
        self.studio.controller.loop = bool(self.loop.value)

    def _on_timeline(self, _event) -> None:
        self.studio.controller.seek(self._start + float(self.timeline.value))

    def _on_jump(self, event) -> None:
        target = self._jumps.get(event.target.value)
        if target is not None:
            self.studio.controller.seek(target)

    def _update_strip(self, frame: Frame) -> None:
        levels = getattr(frame, "diagnostic_timeline", None) or []
        key = (frame.start, frame.duration, tuple(levels))
        if key == self._strip_key:
            return  # markdown and options resend on assignment: only when they change
        self._strip_key = key
        self.strip.content = strip_markdown(strip_cells(levels, frame.start, frame.duration))
        self._jumps = jump_targets(levels, frame.start)
        if self._jumps:
            self.jumps.options = tuple(self._jumps)
        self.jumps.visible = bool(self._jumps)

    def update(self, frame: Frame) -> None:
        self._start, self._done = frame.start, frame.done
        self._update_strip(frame)
        length = max(frame.duration, TIMELINE_STEP_S)
        if self.timeline.max != length:
            self.timeline.max = float(math.ceil(length / TIMELINE_STEP_S) * TIMELINE_STEP_S)
        shown = frame.time if frame.seeking_to is None else frame.seeking_to  # the slider stays where it was dragged
        self.timeline.value = float(min(max(shown - frame.start, 0.0), self.timeline.max))
        label = label_from_speed(frame.speed)
        if label is not None:
            self.speed.value = label
        self.loop.value = frame.loop
        self.play.label = "Pause" if frame.playing else "Play"
        self.play.icon = "player-pause" if frame.playing else "player-play"
        rate = f"{frame.rate:.1f}x" if frame.playing else "paused"
        state = " · end of log" if frame.done else ""
        if frame.seeking_to is not None:  # the state on screen is still the old one until the seek is done
            state = f" · **seeking to t {format_clock(frame.seeking_to - frame.start)} ...**"
        self.clock.content = (
            f"**t** {format_clock(frame.time - frame.start)} / {format_clock(frame.duration)}"
            f" &nbsp; **rate** {rate}{state}"
        )

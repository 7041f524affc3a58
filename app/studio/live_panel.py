"""The Live panel (studio `--connect`), in place of the replay controls: the connection, each subscribed topic's
message age and drops, the recording, what is published to the robot, and Pause.

Pause freezes the view; the estimator goes on with the robot's messages (`ReplayController.live`). Nothing here
chooses where to connect, what to record or what to publish: those come from the command line only
(`--connect`, `--record-to`, `--publish`), and the page only shows them.
"""

from __future__ import annotations

from app.studio.frame import Frame
from app.studio.panel import Panel

STALE_AFTER_S = 1.0  # a topic whose last message is older than this is shown in amber


def age_text(age_s: float | None) -> str:
    if age_s is None:
        return "none yet"
    text = f"{age_s:.1f} s" if age_s < 60 else f"{age_s / 60:.0f} min"
    return f"<span style='color:#b26a00'>{text}</span>" if age_s > STALE_AFTER_S else text


def topics_markdown(status) -> str:
    rows = ["| topic | received | last | dropped |", "| --- | ---: | ---: | ---: |"]
    for row in status.topics:
        rows.append(f"| `{row.topic}` | {row.received} | {age_text(row.age_s)} ago | {row.dropped} |")
    return "\n".join(rows)


def connection_markdown(status) -> str:
    state = status.state
    colour = "#2e9d4e" if state == "connected" else "#d93025"
    text = f"<span style='color:{colour}'>**{state}**</span> · `{status.url}`"
    if status.connections > 1:
        text += f" · reconnected {status.connections - 1}x"
    if status.bad_frames:
        text += f"\n\n{status.bad_frames} bad frames (first: {status.problems[0] if status.problems else '?'})"
    return text


def outputs_markdown(status) -> str:
    lines = []
    if status.recording is not None:
        path, count = status.recording
        lines.append(f"**recording** to `{path}`: {count} messages")
    sends = ", ".join(f"`{t}` ({status.sent.get(t, 0)})" for t in status.publishing)
    if status.client_publish:
        lines.append(f"**publishing** to the robot: {sends}")
    else:
        lines.append("**not publishing**: the server offers no clientPublish (a seed stays in the studio)")
    return "\n\n".join(lines)


class LivePanel(Panel):
    title = "Live"
    modes = ("live",)

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title):
            self.connection = gui.add_markdown("**connecting**")
            self.pause = gui.add_button(
                "Pause view",
                icon="player-pause",
                hint="Freeze the view; the estimator goes on with the robot's messages",
            )
            self.clock = gui.add_markdown("")
            self.topics = gui.add_markdown("")
            self.outputs = gui.add_markdown("")
        self.pause.on_click(self.callback(self._on_pause))

    def _on_pause(self, _event) -> None:
        controller = self.studio.controller
        controller.playing = not controller.playing

    def update(self, frame: Frame) -> None:
        status = frame.live
        if status is None:
            return
        self.pause.label = "Pause view" if frame.playing else "Resume view"
        self.pause.icon = "player-pause" if frame.playing else "player-play"
        self.connection.content = connection_markdown(status)
        view = "live" if frame.playing else "**paused** (the estimator goes on)"
        self.clock.content = f"**stamp** {frame.time:.3f} s · {frame.time - frame.start:.1f} s since the first · {view}"
        self.topics.content = topics_markdown(status)
        self.outputs.content = outputs_markdown(status)

"""The replay thread: the only code that touches the Session, paced by a replay clock.

GUI callbacks never call the Session. They change settings (play, speed, loop) under a lock or post an
action (a function of the session) to a queue; this thread runs the actions between messages, steps the
session as fast as the clock allows, and every `frame_period` hands a captured frame to `publish`, which
must not block (the renderer keeps only the newest frame, so slow drawing skips frames, never updates).

A/B: `companion` (None unless a B is loaded, `app.studio.ab_session.Companion`) is a second Session that follows
this one: after every action and seek it takes the session's events and clock (`follow`), after every message
the session steps its clock (`follow_clock`), so seeks, re-runs and play move both.

Live (`live` True, a `prism_loc.live` session): no replay clock; the thread steps whatever has arrived, always,
and Pause only stops the frames (the view freezes while the estimator goes on).
"""

from __future__ import annotations

import math
import queue
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from prism_loc.errors import UserError

AS_FAST_AS_POSSIBLE = math.inf
FRAME_PERIOD_S = 1.0 / 15.0  # frames captured for drawing at most ~15 Hz
# When the filter falls behind the clock by more than this much wall time, the clock waits for it
# instead of bursting to catch up later (s).
MAX_LAG_S = 0.25
LIVE_STATUS_PERIOD_S = 0.5  # live, nothing arriving: a frame this often anyway, so the message ages count up


class ReplayController:
    """Owns the Session on one thread; `post` actions to it, set `playing` / `speed` / `loop` from anywhere."""

    def __init__(
        self,
        publish: Callable[[Any, ReplayController], None],
        on_error: Callable[[str], None] = lambda message: None,
        frame_period: float = FRAME_PERIOD_S,
    ) -> None:
        self._publish = publish
        self._on_error = on_error
        self.frame_period = frame_period
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._actions: queue.SimpleQueue[tuple[Callable[[Any], Any], Future]] = queue.SimpleQueue()
        self._pending_seek: float | None = None
        self._playing = False
        self._speed = 1.0
        self.loop = False
        self.session: Any = None  # only this thread uses it once started
        self.companion: Any = None  # B beside the session (A/B), or None; only this thread uses it
        self.rate = 0.0  # measured log seconds per wall second while playing
        self.seeking_to: float | None = None  # log s of the seek being replayed now (the page says so), else None
        self.frames_published = 0
        self._dirty = True
        self._anchor: tuple[float, float] | None = None  # (wall, log) where the clock was last set
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prism-loc-replay", daemon=True)
        # live (a `LiveSession` is open): the estimator takes the robot's messages as they come, whatever `playing`
        # says; `playing` is whether the view follows it (False: the view is frozen, the page says "paused")
        self.live = False
        self._live_frame_at = 0.0

    # --- settings (any thread) ---
    @property
    def playing(self) -> bool:
        return self._playing

    @playing.setter
    def playing(self, value: bool) -> None:
        with self._lock:
            changed = self._playing != bool(value)
            self._playing = bool(value)
            self._anchor = None
        if changed:
            self.rate = 0.0  # a paused replay has no rate: the page shows "paused" with the Play button at once
            self._dirty = True  # a frame now, so the button and the clock say so without waiting for an event
        self._wake.set()

    @property
    def speed(self) -> float:
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        if not (value > 0):
            raise UserError(f"replay speed: expected a positive factor, got {value!r}")
        with self._lock:
            self._speed = float(value)
            self._anchor = None
        self._wake.set()

    def post(self, action: Callable[[Any], Any]) -> Future:
        """Run `action(session)` on the replay thread before the next message; the future holds its result."""
        future: Future = Future()
        self._actions.put((action, future))
        self._wake.set()
        return future

    def seek(self, t: float) -> None:
        """Seek to log time t; several seeks before the thread gets to them collapse into the last one."""
        with self._lock:
            self._pending_seek = float(t)
        self._wake.set()

    def request_frame(self) -> None:
        """Publish a frame soon even when nothing moved (a layer was toggled, a panel changed)."""
        self._dirty = True
        self._wake.set()

    def call(self, action: Callable[[Any], Any], timeout: float = 30.0) -> Any:
        """Post `action` and wait for its result (tests, the benchmark; never from the replay thread)."""
        return self.post(action).result(timeout)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    # --- the thread ---
    def _run(self) -> None:
        last_publish = 0.0
        last_rate_sample: tuple[float, float] | None = None
        while not self._stop.is_set():
            self._run_actions()
            session = self.session
            now = time.perf_counter()
            if session is not None and self.live:
                self._advance_live(session)
            elif session is not None and self._playing:
                self._advance(session, now)
                if last_rate_sample is not None and session.time < last_rate_sample[1]:
                    last_rate_sample = (now, session.time)  # a loop wrap or a seek back: no rate over the jump
                elif last_rate_sample is not None and now - last_rate_sample[0] >= 0.5:
                    # replay rate over the last half second, smoothed so the number is readable
                    sample = (session.time - last_rate_sample[1]) / (now - last_rate_sample[0])
                    self.rate = sample if self.rate == 0.0 else 0.5 * self.rate + 0.5 * sample
                    last_rate_sample = (now, session.time)
                elif last_rate_sample is None:
                    last_rate_sample = (now, session.time)
            else:
                last_rate_sample = None
                self.rate = 0.0
            now = time.perf_counter()
            if self._dirty and now - last_publish >= self.frame_period:
                last_publish = now
                self._dirty = False
                self._safe(lambda session=session: self._publish(session, self))
                self.frames_published += 1
            if (not self._playing and not self.live) or session is None:
                self._wake.wait(self.frame_period)
                self._wake.clear()

    def _run_actions(self) -> None:
        with self._lock:
            seek, self._pending_seek = self._pending_seek, None
        if seek is not None and self.session is not None:
            # A seek replays from the nearest snapshot, seconds on a 3D backend: a frame first, so the page says
            # "seeking to t" over the old state instead of showing it as if nothing happened.
            self.seeking_to = seek
            self._safe(lambda session=self.session: self._publish(session, self))
            try:
                self._safe(lambda: self.session.seek(seek))
            finally:
                self.seeking_to = None
            self._follow()
            self._anchor = None
            self._dirty = True
        while True:
            try:
                action, future = self._actions.get_nowait()
            except queue.Empty:
                return
            try:
                result = action(self.session)
                self._follow()  # before the future resolves: whoever waits on it sees B in step
                future.set_result(result)
            except BaseException as exc:  # the future carries it; the page shows it
                future.set_exception(exc)
                self._report(exc)
                self._follow()
            self._anchor = None
            self._dirty = True

    def _advance(self, session: Any, now: float) -> None:
        """Step messages until the session reaches the clock, or one frame period of work is spent."""
        if session.done:
            if self.loop:
                self._safe(lambda: session.seek(session.start))
                self._follow()
                self._anchor = None
            else:
                self._playing = False
            self._dirty = True
            return
        with self._lock:
            speed = self._speed
            if self._anchor is None:
                self._anchor = (now, session.time)
            anchor_wall, anchor_log = self._anchor
        target = math.inf if math.isinf(speed) else anchor_log + (now - anchor_wall) * speed
        deadline = now + self.frame_period
        stepped = False
        while session.time < target and not session.done and time.perf_counter() < deadline:
            if not self._safe(session.step):
                self._playing = False
                break
            if self.companion is not None:
                self._follow(clock_only=True)
            stepped = True
        if stepped:
            self._dirty = True
        if not math.isinf(speed) and target - session.time > MAX_LAG_S * speed:
            with self._lock:
                self._anchor = (time.perf_counter(), session.time)  # behind: let the clock wait for the filter
        if not stepped:
            self._wake.wait(min(self.frame_period, 0.01))
            self._wake.clear()

    def _advance_live(self, session: Any) -> None:
        """Step the messages that have arrived, for at most one frame period (a step waits `poll_s` for one)."""
        deadline = time.perf_counter() + self.frame_period
        stepped = False
        while not session.done and time.perf_counter() < deadline:
            try:
                result = session.step()
            except Exception as exc:
                self._report(exc)
                break  # reported in the page; the next loop takes the next message
            if result is None:
                break  # nothing waits: draw, then poll again
            stepped = True
        if self._playing and (stepped or time.perf_counter() - self._live_frame_at > LIVE_STATUS_PERIOD_S):
            self._dirty = True  # a frame with the new state, or at least the ages of the messages
            self._live_frame_at = time.perf_counter()

    def _follow(self, clock_only: bool = False) -> None:
        """B onto the session's events and clock (or its clock only); a B that fails is cleared, A plays on."""
        companion, session = self.companion, self.session
        if companion is None or session is None:
            return
        try:
            companion.follow_clock(session) if clock_only else companion.follow(session)
        except Exception as exc:
            self.companion = None
            if not isinstance(exc, UserError):
                traceback.print_exception(exc)
            self._on_error(f"B stopped and was cleared: {exc}")

    def _safe(self, fn: Callable[[], Any]) -> bool:
        try:
            fn()
            return True
        except BaseException as exc:
            self._report(exc)
            return False

    def _report(self, exc: BaseException) -> None:
        if isinstance(exc, UserError):
            self._on_error(str(exc))
        else:
            traceback.print_exception(exc)
            self._on_error(f"internal error: {exc.__class__.__name__}: {exc}")


def step_one_scan(session: Any, is_scan: Callable[[Any], bool]) -> Any:
    """Step messages up to and including the next one that `is_scan` accepts; returns that StepResult or None."""
    while not session.done:
        result = session.step()
        if result is None:
            return None
        if is_scan(result):
            return result
    return None

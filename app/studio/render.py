"""The renderer thread: draws the newest frame, at most `max_hz`, skipping frames it cannot keep up with.

The replay thread hands frames over with `submit`, which never blocks: the mailbox holds one frame and a
newer one replaces it. So a slow browser link or a slow scene encode costs frames, never filter updates.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

MAX_RENDER_HZ = 15.0


class FrameRenderer:
    def __init__(self, draw: Callable[[Any], None], max_hz: float = MAX_RENDER_HZ) -> None:
        self._draw = draw
        self._period = 1.0 / max_hz
        self._slot: Any = None
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._stop = threading.Event()
        self.submitted = 0
        self.drawn = 0
        self.last_draw_ms = 0.0
        self.last_frame: Any = None  # the frame on screen, for tests and the benchmark
        self._thread = threading.Thread(target=self._run, name="prism-loc-render", daemon=True)

    @property
    def skipped(self) -> int:
        """Frames replaced in the mailbox before they were drawn."""
        with self._lock:
            pending = 1 if self._slot is not None else 0
            return self.submitted - self.drawn - pending

    def submit(self, frame: Any) -> None:
        with self._lock:
            self._slot = frame
            self.submitted += 1
        self._ready.set()

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._ready.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def draw_now(self, frame: Any) -> None:
        """Draw on the calling thread (tests and the benchmark, which time one frame)."""
        t0 = time.perf_counter()
        self._draw(frame)
        self.last_draw_ms = 1e3 * (time.perf_counter() - t0)
        self.last_frame = frame

    def _run(self) -> None:
        while not self._stop.is_set():
            self._ready.wait()
            self._ready.clear()
            with self._lock:
                frame, self._slot = self._slot, None
            if frame is None:
                continue
            t0 = time.perf_counter()
            try:
                self.draw_now(frame)
            except Exception:  # a drawing bug must not kill the page; it is printed for us
                traceback.print_exc()
            with self._lock:
                self.drawn += 1
            rest = self._period - (time.perf_counter() - t0)
            if rest > 0:
                self._stop.wait(rest)

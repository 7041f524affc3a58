"""A session on a live robot: the replay `Session`, fed from a Foxglove WebSocket stream instead of a file.

Everything between a message and the estimator is the log path's: the topics a backend needs are found by type
(`replay.inputs.resolve_inputs`, `input_roles`), messages are decoded and checked by the same readers
(`live.reader`), put in stamp order by the same rule (`io.replay.StampOrder`) and fed by role by the same
`SessionInputs.feed`; events (seeds, parameter changes) are the session's. What differs is the clock: the
messages' stamps as they arrive, never a seek (there is nothing to go back to) and no snapshots; a step with no
message waiting returns None after `poll_s`, and the session is done only once the link is closed.

`open_live(url, ...)` connects, waits for the server's channels, subscribes to what the backend reads and opens
the session on the first message; `session.live` (a `LiveLink`) holds the client, stream, recorder and
publisher. `run_live(session, ...)` drives it headless.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.io.log_base import LogMessage
from prism_loc.io.replay import StampOrder
from prism_loc.live.client import FoxgloveClient
from prism_loc.live.publish import LivePublisher
from prism_loc.live.reader import LiveLogReader
from prism_loc.live.recorder import LiveRecorder, check_record_path
from prism_loc.live.stream import LiveStream, RawMessage
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS
from prism_loc.replay.inputs import input_roles, resolve_inputs
from prism_loc.replay.open_session import session_params_and_map
from prism_loc.replay.session import REORDER_WINDOW, Session
from prism_loc.replay.timeline import StepResult

POLL_S = 0.02  # s a step waits for a message before returning None (the studio's thread then draws a frame)
CONNECT_WAIT_S = 10.0  # s to wait for the server's channels, then for the first message


def check_url(url: str) -> str:
    """A ws:// or wss:// URL (from the command line only: the page never chooses where the studio connects)."""
    if not isinstance(url, str) or not url.startswith(("ws://", "wss://")) or len(url) > 2048:
        raise UserError(f"--connect {url!r:.100}: expected a ws://HOST:PORT (or wss://) URL of a foxglove_bridge")
    return url


@dataclass
class LiveLink:
    """What connects a live session to the robot (for the page's live panel and the studio's seed button)."""

    url: str
    client: FoxgloveClient
    stream: LiveStream
    publisher: LivePublisher
    recorder: LiveRecorder | None = None
    subscribed: list[str] = field(default_factory=list)
    echoes: int = 0  # our own /initialpose served back by the robot: dropped, neither a seed nor recorded

    def close(self) -> None:
        self.client.close()
        self.stream.close()
        if self.recorder is not None:
            self.recorder.close()


class LiveSession(Session):
    """`Session` over a `LiveLogReader` (module docstring); `live` is its LiveLink."""

    live: LiveLink

    def __init__(self, reader: LiveLogReader, poll_s: float = POLL_S, **session_args: Any) -> None:
        self.poll_s = float(poll_s)
        super().__init__(reader.path, reader=reader, snapshot_interval=math.inf, **session_args)

    @property
    def done(self) -> bool:
        return self.reader.closed and self._next is None and not self._ready

    def seek(self, t: float) -> None:
        raise UserError("a live session cannot seek: it runs on the robot's messages as they arrive")

    def step(self) -> StepResult | None:
        result = super().step()
        if result is not None:
            self.live.publisher.after_step(self, result)
        return result

    def close(self) -> None:
        self.live.close()
        self.reader.close()

    def _dispatch(self, message: LogMessage, stamp: float) -> StepResult:
        if self.live.recorder is not None:  # where a seed posted from now on goes in the recording
            self.live.recorder.processed_through(message.log_time)
        return super()._dispatch(message, stamp)

    def _open_replay(self, start: float | None) -> None:
        self._replay = StampOrder(self.reader, self.reorder_window)  # what restart() resets: the order, not the link
        self._ready: deque[LogMessage] = deque()
        self._next: LogMessage | None = None
        self._exhausted = False
        self._last_arrival = time.monotonic()

    def _peek(self) -> LogMessage | None:
        if self._next is None:
            if not self._ready and not self.reader.closed:
                message = self.reader.poll(self.poll_s)
                if message is not None:
                    self._ready.extend(self._replay.push(message))
                    self._last_arrival = time.monotonic()
                elif time.monotonic() - self._last_arrival > self.reorder_window:
                    # a quiet stream: what waits for later messages to order it against is released, rather
                    # than held until the robot speaks again (a later one older than it is dropped as late)
                    self._ready.extend(self._replay.flush())
            if self._ready:
                self._next = self._ready.popleft()
        return self._next


def advertised_index(url: str, wait_s: float = CONNECT_WAIT_S) -> Any:
    """The topics and types the server at `url` advertises (a LogIndex, as a log's), read on a connection of its
    own before any session opens: what `--connect` chooses a backend from. UserError as `open_live`'s."""
    client = FoxgloveClient(check_url(url), lambda raw: None).start()
    try:
        if not client.wait_advertised(wait_s):
            raise UserError(
                f"{url}: no Foxglove WebSocket server advertised any topic within {wait_s:g} s ({client.status})"
            )
        return LiveLogReader(url, client.channels(), LiveStream()).index
    finally:
        client.close()


def open_live(
    url: str,
    map_path: str | Path | None = None,
    backend: str = "laser2d",
    params: Any = None,
    params_path: str | Path | None = None,
    overrides: Iterable[str] = (),
    seed: int = 0,
    topics: dict[str, str] | None = None,
    record_to: str | Path | None = None,
    publish: bool = False,
    reorder_window: float = REORDER_WINDOW,
    wait_s: float = CONNECT_WAIT_S,
    max_map_cells: int = DEFAULT_MAX_MAP_CELLS,
    stream: LiveStream | None = None,
) -> LiveSession:
    """Connect to the Foxglove WebSocket server at `url` and open a LiveSession of `backend` on the map file.

    Parameters as `open_session`; `record_to`: a new .mcap the stream is written to; `publish`: our pose and status
    to the robot (`live.publish`). UserError when no server answers or no message comes within `wait_s` s."""
    url = check_url(url)
    if record_to is not None:
        check_record_path(record_to)
    spec = backend_spec(backend)
    params, world = session_params_and_map(backend, map_path, params, params_path, overrides, False, max_map_cells)
    if world is None and spec.map_required:
        raise UserError(f"--connect: backend {backend} needs a map file (--map), a live session reads no /map")
    stream = stream or LiveStream()
    recorder = LiveRecorder(record_to) if record_to is not None else None
    publisher = LivePublisher(None, results=publish, recorder=recorder)

    def on_message(raw: RawMessage) -> None:
        if publisher.is_own_seed(raw.topic, raw.data):
            link.echoes += 1
            return
        if recorder is not None:
            recorder.write(raw)
        stream.put(raw)

    client = publisher.client = FoxgloveClient(url, on_message)
    link = LiveLink(url, client, stream, publisher, recorder)
    client.start()
    try:
        if not client.wait_advertised(wait_s):
            raise UserError(
                f"{url}: no Foxglove WebSocket server advertised any topic within {wait_s:g} s ({client.status})"
            )
        reader = LiveLogReader(url, client.channels(), stream)
        resolved = resolve_inputs(reader.index, url, params, topics, map_given=world is not None)
        link.subscribed = list(input_roles(resolved, spec, use_log_initial_pose=True))
        client.subscribe_topics(link.subscribed)
        if not stream.wait_for_any(wait_s):
            raise UserError(
                f"{url}: subscribed to {', '.join(link.subscribed)} but no message came within {wait_s:g} s"
            )
        reader = LiveLogReader(url, client.channels(), stream)  # its clock starts at the first message
        session = LiveSession(
            reader, grid=world, backend=backend, params=params, seed=seed, topics=topics, reorder_window=reorder_window
        )
    except BaseException:
        link.close()
        raise
    session.live = link
    return session


def run_live(
    session: LiveSession, idle_s: float = 2.0, until: float | None = None, after_step: Callable | None = None
) -> int:
    """Step `session` until no message came for `idle_s` s of wall time (or its stamps pass `until`); the steps."""
    steps, last = 0, time.monotonic()
    while not session.done and time.monotonic() - last < idle_s:
        result = session.step()
        if result is None:
            continue
        steps, last = steps + 1, time.monotonic()
        if after_step is not None:
            after_step(result)
        if until is not None and result.stamp >= until:
            break
    return steps

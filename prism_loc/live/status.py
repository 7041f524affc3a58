"""What the page shows of a live link instead of a timeline: the connection, each topic's age and drops, the
recording and what is published back. A plain copy, taken on the session's thread and drawn on another."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from prism_loc.io.log_base import seconds
from prism_loc.live.protocol import CLIENT_PUBLISH
from prism_loc.live.publish import DIAGNOSTICS_TOPIC, INITIAL_POSE_TOPIC, POSE_TOPIC


@dataclass(frozen=True)
class TopicRow:
    topic: str
    received: int
    dropped: int  # from the queue: the estimator was behind
    age_s: float | None  # s since its last message arrived (wall clock); None: none yet
    last_stamp: float | None  # s, the log time of its last message


@dataclass(frozen=True)
class LiveStatus:
    url: str
    state: str  # "connected", "connecting", "reconnecting in 2.0 s (why)", "closed"
    connections: int
    client_publish: bool  # the server lets us publish (/initialpose)
    topics: list[TopicRow] = field(default_factory=list)
    bad_frames: int = 0
    problems: list[str] = field(default_factory=list)
    recording: tuple[str, int] | None = None  # (path, messages written)
    publishing: tuple[str, ...] = ()  # what we publish to the robot (--publish adds the pose and diagnostics)
    sent: dict[str, int] = field(default_factory=dict)  # messages sent per topic


def live_status(link: Any, now: float | None = None) -> LiveStatus:
    """The status of `link` (a `LiveLink`) at monotonic time `now` (default: now)."""
    now = time.monotonic() if now is None else now
    client, stats = link.client, link.stream.snapshot()
    rows = []
    for topic in link.subscribed:
        s = stats.get(topic)
        if s is None:
            rows.append(TopicRow(topic, 0, 0, None, None))
        else:
            age = None if s.last_received is None else max(now - s.last_received, 0.0)
            stamp = None if s.last_log_ns is None else seconds(s.last_log_ns)
            rows.append(TopicRow(topic, s.received, s.dropped, age, stamp))
    recorder = link.recorder
    publishing = (
        (INITIAL_POSE_TOPIC, POSE_TOPIC, DIAGNOSTICS_TOPIC) if link.publisher.results else (INITIAL_POSE_TOPIC,)
    )
    return LiveStatus(
        url=link.url,
        state=client.status,
        connections=client.connections,
        client_publish=CLIENT_PUBLISH in client.capabilities,
        topics=rows,
        bad_frames=client.bad_frames,
        problems=list(client.problems[:3]),
        recording=None if recorder is None else (str(recorder.path), recorder.total),
        publishing=publishing,
        sent=dict(link.publisher.sent),
    )

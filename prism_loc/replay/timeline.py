"""The replay timeline's items and ordering rules, apart from the Session that walks them.

The timeline merges the log's messages (header-stamp order) with the user's events. An event at stamp s comes
after every message with stamp <= s and before the first message with stamp > s; /tf_static is timeless
(tf2 applies it at all times), so it is due at once.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

from prism_loc.backend import UpdateResult
from prism_loc.io.replay import LogMessage, stamp_of
from prism_loc.messages import TFMessage

USER_SEEDS = ("initial_pose", "global_localization")  # events that say where the robot is, or to search for it
LOG_POSE_OVERRIDDEN = "log /initialpose ignored after a user seed"


@dataclass
class Event:
    """A user action on the timeline: kind "initial_pose" (payload (pose (3,) x y yaw or (6,) x y z roll pitch yaw,
    covariance (3, 3) or (6, 6))), "params"
    (payload the parameters) or "global_localization" (payload None)."""

    stamp: float  # s
    kind: str
    payload: Any


@dataclass
class StepResult:
    stamp: float  # s, header stamp of the message
    topic: str
    update: UpdateResult | None


def timeline_stamp(item: Event | LogMessage) -> float:
    """Where an item sits on the timeline."""
    if isinstance(item, Event):
        return item.stamp
    if isinstance(item.msg, TFMessage) and item.msg.static:
        return -math.inf
    return stamp_of(item.msg)


def events_through(events: list[Event], stamp: float) -> int:
    """How many of the (stamp-sorted) events come at or before `stamp`: where an event at `stamp` is inserted,
    and how many a state taken at `stamp` has applied."""
    return bisect.bisect_right([e.stamp for e in events], stamp)


def user_seeded_before(events: list[Event], stamp: float) -> bool:
    """The user's word wins: a seed or a global localization posted on the timeline before `stamp` means a
    pose recorded in the log at `stamp` is not applied (derived from the events, so seeks agree)."""
    return any(e.kind in USER_SEEDS and e.stamp < stamp for e in events)

"""What a replay session adds to its estimator's diagnostics: the log's unusable messages, and the `SessionView`
(`prism_loc.diagnostics`) of what the session has seen that the estimator has not.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.backends import BackendSpec
from prism_loc.diagnostics import MAX_NEFF_UPDATES, SessionView
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.replay.inputs import sensor_input
from prism_loc.replay.record import ReplayRecord


def skipped_messages(reader: Any) -> dict[str, Any]:
    """What the log reader skipped as undecodable or unusable (LogReader.skipped): total `count`, `per_topic`
    counts and the first reason per topic (`reasons`). Counted once per message however often it is read."""
    per_topic = dict(getattr(reader, "skipped", {}))
    reasons = dict(getattr(reader, "skip_reasons", {}))
    return {"count": int(sum(per_topic.values())), "per_topic": per_topic, "reasons": reasons}


def note_skipped(state: EstimatorState, skipped: dict[str, Any]) -> EstimatorState:
    """`state` (changed in place) with the `skipped_messages` count; any skipped makes an OK a WARN, with their
    count and the first reason in the message."""
    state.diagnostics["skipped_messages"] = skipped["count"]
    if skipped["count"]:
        count = skipped["count"]
        first = next(iter(skipped["reasons"].values()), "no reason given")
        note = f"{count} message{'s' if count != 1 else ''} skipped as unusable (first: {first})"
        state.level = "WARN" if state.level == "OK" else state.level
        state.message = f"{state.message}; {note}" if state.message else note
    return state


def session_view(
    start: float,
    spec: BackendSpec,
    grid: OccupancyGrid | None,
    topics: dict[str, str | None],
    record: ReplayRecord,
    dropped_zero_stamps: dict[str, int],
) -> SessionView:
    """The view of a replay of a log starting at `start` (s) by `spec`'s backend on `grid`, reading `topics`, that
    has recorded `record` and dropped `dropped_zero_stamps` (topic -> messages stamped 0) since its last seek."""
    role, topic = sensor_input(spec, topics)
    recent = record.updates.last(MAX_NEFF_UPDATES)
    last_update = recent[-1].stamp if recent else None
    fractions = np.array([u.ess / u.particle_count if u.particle_count else np.nan for u in recent], dtype=float)
    return SessionView(
        start=start,
        has_map=grid is not None or not spec.map_required,  # fusion3d also runs without one
        map_given=grid is not None,
        input_topic=topic,
        input_kind="cloud" if role == "points" else "scan",
        input_stamps=record.scans.arrays(),
        last_update_stamp=last_update,
        recent_neff_fractions=fractions,
        zero_stamps_dropped=int(dropped_zero_stamps.get(topic, 0)) if topic else 0,
    )

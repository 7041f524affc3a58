"""What a replay session adds to its estimator's diagnostics: the log's unusable messages, the `SessionView`
(`prism_loc.diagnostics`) of what the session has seen that the estimator has not, and the `Session` mixin
`SessionDiagnostics` that says them: `state()`, `diagnostics(now)`, the timeline of levels, the replay's drops.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState, status_state
from prism_loc.backends import BackendSpec
from prism_loc.diagnostics import (
    MAX_NEFF_UPDATES,
    DiagnosticsParams,
    DiagnosticStatus,
    DiagnosticTimeline,
    SessionView,
    bounded_gap,
    diagnose,
    status_name,
    tick_times,
)
from prism_loc.io.replay import Replay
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


class SessionDiagnostics:
    """The status side of `Session`, which sets what this reads (its clock, record, replay and estimator)."""

    diagnostics_params: DiagnosticsParams
    backend: str
    _backend: BackendSpec
    grid: OccupancyGrid | None
    topics: dict[str, str | None]
    _record: ReplayRecord
    _replay: Replay
    _diagnostic_ticks: DiagnosticTimeline
    _cursor: float
    _estimator: Any
    events: list
    reader: Any

    def state(self) -> EstimatorState:
        """The estimator's state plus what only the session knows: messages the log reader skipped as unusable
        make an OK a WARN, with their count and the first reason (`skipped_messages`)."""
        return note_skipped(self._estimator.state(), self.skipped_messages())

    def diagnostics(self, now: float | None = None) -> DiagnosticStatus:
        """The seed's diagnostic status (`prism_loc.diagnostics`) at log time `now` (default: the replay clock), from
        what has been processed so far; evaluate's /diagnostics calls it once per second of log time."""
        zero_stamps = self._replay.dropped_zero_stamps
        view = session_view(self.start, self._backend, self.grid, self.topics, self._record, zero_stamps)
        now = self.time if now is None else float(now)
        state = note_skipped(status_state(self._estimator), self.skipped_messages())  # no drawables: not read
        return diagnose(view, state, now, self.diagnostics_params, status_name(self.backend))

    def diagnostic_timeline(self) -> list[tuple[float, str]]:
        """(tick s, level) at every start + k s the replay has passed, in time order (kept across seeks; ticks from
        an inserted event on are dropped until replayed). At the end of the log, the ticks up to its end too."""
        timeline = self._diagnostic_ticks
        timeline.events_changed(self.events)
        if self.done:
            for k in bounded_gap(tick_times(self.start, self._cursor, self.end, timeline.period)):
                if k not in timeline.ticks:
                    timeline.record(k, self.diagnostics(timeline.time_of(k)))
        return timeline.levels()

    def skipped_messages(self) -> dict[str, Any]:
        """What the log reader skipped as undecodable or unusable (LogReader.skipped): total `count`, `per_topic`
        counts and the first reason per topic (`reasons`). Counted once per message however often it is read."""
        return skipped_messages(self.reader)

    @property
    def replay_stats(self) -> dict[str, Any]:
        """What the current Replay dropped (zero stamps per topic) and found late; since the last restart/seek."""
        return {
            "dropped_zero_stamps": dict(self._replay.dropped_zero_stamps),
            "late": dict(self._replay.late),
        }

    def _diagnostic_tick(self, stamp: float) -> None:
        """Every tick in (cursor, stamp]: its status sees every message stamped before it."""
        timeline = self._diagnostic_ticks
        ticks = tick_times(self.start, self._cursor, stamp, timeline.period)
        if len(ticks):
            timeline.events_changed(self.events)
            for k in bounded_gap(ticks):
                timeline.record(k, self.diagnostics(timeline.time_of(k)))

"""A replay session: one estimator driven over one log, with the user's actions on the same timeline.

The timeline merges the log's messages (header-stamp order, `prism_loc.io.replay.Replay`) with the user's
events (initial poses, parameter changes, global localization starts), ordered by the rules of
`prism_loc.replay.timeline`, so any replay of the same log, events and seed reproduces the same estimates bit for bit.

Seeking rests on snapshots: every `snapshot_interval` s of log time the session stores the estimator's
`snapshot()` and the lengths of its histories, taken when everything with stamp <= S is processed and
nothing later. `seek(t)` restores the latest snapshot S <= t and resumes with `Replay(start=S)`, whose
contract is to yield exactly the messages of the full replay with stamp > S.

The read-only histories (`SessionHistories`, session_histories.py) and the status the session says
(`SessionDiagnostics`, session_diagnostics.py) are mixins of their own; this file is the clock, the events and
the seeks. Pure core: no viser, no threads; the app owns the thread and the lock.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc.backend import UpdateResult, published_map_to_odom
from prism_loc.backends import backend_spec
from prism_loc.diagnostics import DiagnosticsParams, DiagnosticTimeline
from prism_loc.errors import UserError
from prism_loc.io.log_reader import LogReader, open_log
from prism_loc.io.replay import LogMessage, Replay, stamp_of
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.params import validate
from prism_loc.replay.inputs import wire_inputs
from prism_loc.replay.record import ReplayRecord
from prism_loc.replay.session_diagnostics import SessionDiagnostics
from prism_loc.replay.session_histories import SessionHistories
from prism_loc.replay.snapshots import Snapshot, SnapshotStore
from prism_loc.replay.timeline import Event, StepResult, events_through, timeline_stamp
from prism_loc.replay.topics import OdometrySource

PROGRESS_EVERY = 200  # messages between progress callbacks in run_to_end
# s of log time the replay holds messages to put them in stamp order. Real logs need more than Replay's
# 0.1 s default: in the Olin TurtleBot 4 bag /odom lags its log time by up to 0.32 s, and a 0.1 s window
# drops 92 /tf and /odom messages as late, 0.5 s none.
REORDER_WINDOW = 0.5


class Session(SessionHistories, SessionDiagnostics):
    """Drives `backend` over the log at `log_path` (see the module docstring for the timeline).

    Topics are found by type unless named in `topics` (role -> topic; roles in `replay.topics.ROLES`);
    the map is `grid` or the log's first OccupancyGrid. Clock: `time`, `start`, `end`, `duration`,
    `progress`, `done`; `step()`, `run_until(t)`, `run_to_end()`, `seek(t)`. Events: `post_initial_pose`,
    `start_global_localization`, `set_params`, `rerun_from_here`, `restart`. Histories: `updates`, `update_arrays()`,
    `odometry_path()`, `reference_path()` ((K, 4) t, x, y, yaw), `reference_poses()` ((K, 8) t, x, y, z, qx, qy,
    qz, qw), `pose_at(t)`, `odom_at(t)`,
    `scan_trajectory()` (the TF-tree pose at every scan since the first update). Status: `state()` (the estimator's,
    with the log's unusable messages), `skipped_messages()`, `diagnostics(now)` (the seed's status, thresholds
    `diagnostics_params`) and `diagnostic_timeline()` (that status at every second of log the replay passed).
    """

    diagnostics_params: DiagnosticsParams = DiagnosticsParams()  # frozen: assign another to change it

    def __init__(
        self,
        log_path: str | Path,
        grid: OccupancyGrid | None = None,
        backend: str = "laser2d",
        params: Any = None,
        seed: int = 0,
        topics: dict[str, str] | None = None,
        use_log_initial_pose: bool = True,
        snapshot_interval: float = 2.0,
        reorder_window: float = REORDER_WINDOW,
        reader: LogReader | None = None,
    ) -> None:
        self.snapshot_interval = snapshot_interval
        self.log_path = str(log_path)
        # `reader`: messages from elsewhere than a file at log_path (a live stream, `prism_loc.live`)
        self.reader = reader if reader is not None else open_log(log_path)
        self.backend = backend
        self._backend = backend_spec(backend)
        self._backend_cls = self._backend.cls
        self.params = params if params is not None else self._backend_cls.Params()
        validate(self.params, source="params")
        inputs = wire_inputs(self.reader, self.log_path, self._backend, self.params, topics, grid, use_log_initial_pose)
        self.topics = inputs.topics
        self.grid = inputs.grid
        self.odometry: OdometrySource = inputs.odometry
        self._inputs = inputs  # and how each topic's messages are fed (`SessionInputs.feed`)
        self.seed = int(seed)
        self.use_log_initial_pose = use_log_initial_pose
        self.reorder_window = float(reorder_window)
        # /tf_static is latched at the start of a log: fed whole at every restart, so a cold start has the mounts.
        self._static_transforms = self.reader.static_transforms()
        self.events: list[Event] = []
        self.restart()

    @property
    def snapshot_interval(self) -> float:
        """s of log time between the snapshots seeks restore; math.inf for a replay that never seeks back (evaluate,
        tune): an estimator's snapshot is a deep copy of its state (laser2d's TF buffer holds 30 s of /tf), 9 % of
        a headless replay of the Intel log (issue 22). Takes effect from the next snapshot on."""
        return self._snapshot_interval

    @snapshot_interval.setter
    def snapshot_interval(self, seconds: float) -> None:
        if not seconds > 0:
            raise UserError(f"snapshot_interval: expected a positive number of seconds, got {seconds!r}")
        self._snapshot_interval = float(seconds)
        if hasattr(self, "_snapshots"):
            self._snapshots.interval = self._snapshot_interval

    # --- the clock --------------------------------------------------------------------------------------
    @property
    def start(self) -> float:
        return self.reader.index.start

    @property
    def end(self) -> float:
        return self.reader.index.end

    @property
    def duration(self) -> float:
        return self.reader.index.duration

    @property
    def time(self) -> float:
        """s: the replay clock (the last stamp processed, or where run_until / seek stopped)."""
        return max(self._clock, self._cursor)

    @property
    def progress(self) -> float:
        if self.duration <= 0:
            return 1.0 if self.done else 0.0
        return float(min(max((self.time - self.start) / self.duration, 0.0), 1.0))

    @property
    def done(self) -> bool:
        return self._peek() is None and self._applied == len(self.events)

    @property
    def estimator(self) -> Any:
        return self._estimator

    @property
    def params_in_effect(self) -> Any:
        """The parameters the estimator runs with now (the base params or the last applied "params" event)."""
        return self._params_now

    # --- stepping ---------------------------------------------------------------------------------------
    def step(self) -> StepResult | None:
        """Apply due events, then process one message; None at the end of the log."""
        while True:
            item = self._next_item()
            if item is None:
                return None
            result = self._process(item)
            if result is not None:
                return result

    def run_until(self, t: float) -> list[UpdateResult]:
        """Process every message and event with stamp <= t; the filter updates that produced."""
        updates = []
        while (item := self._next_item()) is not None and timeline_stamp(item) <= t:
            result = self._process(item)
            if result is not None and result.update is not None:
                updates.append(result.update)
        self._clock = max(self._clock, float(t))
        return updates

    def run_to_end(self, progress_callback: Callable[[float], None] | None = None) -> list[UpdateResult]:
        updates = []
        processed = 0
        while (item := self._next_item()) is not None:
            result = self._process(item)
            if result is not None and result.update is not None:
                updates.append(result.update)
            processed += 1
            if progress_callback is not None and processed % PROGRESS_EVERY == 0:
                progress_callback(self.progress)
        self._clock = max(self._clock, self.end)
        if progress_callback is not None:
            progress_callback(1.0)
        return updates

    # --- events -----------------------------------------------------------------------------------------
    def post_initial_pose(self, pose: np.ndarray, covariance: np.ndarray, stamp: float | None = None) -> Event:
        """Seed at pose (3,) x y yaw, or (6,) x y z roll pitch yaw for a backend that takes a 6-DoF seed (its
        parameters have initial_pose_roll: lidar3d), with a 3 x 3 (x y yaw) or 6 x 6 (ROS order) covariance."""
        pose = np.asarray(pose, dtype=float).reshape(-1)
        covariance = np.asarray(covariance, dtype=float)
        pose = pose.reshape(6 if len(pose) == 6 else 3)
        covariance = covariance.reshape((6, 6) if covariance.size == 36 else (3, 3))
        stamp = self.time if stamp is None else float(stamp)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(covariance)) and math.isfinite(stamp)):
            raise UserError(
                f"initial pose posted at {stamp:.3f} s (Session.post_initial_pose): pose {pose.tolist()}, "
                f"covariance {covariance.tolist()}; expected finite x, y (m), yaw (rad) (or x y z roll pitch yaw) "
                "and a finite 3 x 3 (or 6 x 6) covariance"
            )
        return self._insert(Event(stamp, "initial_pose", (pose, covariance)))

    def start_global_localization(self, stamp: float | None = None) -> Event:
        """Find the robot on the map from the next scan after `stamp` (default now), with no prior pose."""
        if not callable(getattr(self._estimator, "start_global_localization", None)):
            raise UserError(f"backend {self.backend}: has no global localization")
        return self._insert(Event(self.time if stamp is None else float(stamp), "global_localization", None))

    def set_params(self, params: Any, stamp: float | None = None) -> Event:
        validate(params, source="params")
        return self._insert(Event(self.time if stamp is None else float(stamp), "params", params))

    def rerun_from_here(self, params: Any) -> Event:
        """Run with `params` from the current time on: later parameter events are dropped, earlier ones kept."""
        now = self.time
        self.events = [e for e in self.events if not (e.kind == "params" and e.stamp > now)]
        self._applied = min(self._applied, len(self.events))
        return self.set_params(params, stamp=now)

    def restart(self, seed: int | None = None, params: Any = None, keep_events: bool = True) -> None:
        """Back to the start of the log with a fresh estimator (optionally another seed / base params)."""
        if seed is not None:
            self.seed = int(seed)
        if params is not None:
            validate(params, source="params")
            self.params = params
        if not keep_events:
            self.events = []
        self._estimator = self._backend_cls(self.params, self.grid, self.seed)
        for transform in self._static_transforms:
            self._estimator.add_transform(transform, static=True)
        self._record = ReplayRecord()
        self._params_now = self.params
        self.counts: Counter[str] = Counter()
        self._cursor = -math.inf
        self._clock = self.start
        self._applied = 0
        self._open_replay(None)
        self._snapshots = SnapshotStore(self._take_snapshot(-math.inf), self.snapshot_interval)
        self._diagnostic_ticks = DiagnosticTimeline(self.start)

    # --- seeking ----------------------------------------------------------------------------------------
    def seek(self, t: float) -> None:
        """Move the replay to time t (backwards or forwards); the result equals an uninterrupted replay."""
        self._seek(float(t), force_restore=False)

    def _seek(self, t: float, force_restore: bool) -> None:
        # A snapshot ahead of the current state is restorable while its histories are still held.
        snapshot = self._snapshots.latest_usable(t, self._record.capacities())
        if force_restore or not (snapshot.stamp <= self._cursor <= t):
            self._restore(snapshot)  # else the current state is already between the snapshot and t
        self.run_until(t)
        self._clock = t

    # --- internals --------------------------------------------------------------------------------------
    def _open_replay(self, start: float | None) -> None:
        self._replay = Replay(self.reader, list(self._inputs.roles), start=start, reorder_window=self.reorder_window)
        self._iterator = iter(self._replay)
        self._next: LogMessage | None = None
        self._exhausted = False

    def _peek(self) -> LogMessage | None:
        if self._next is None and not self._exhausted:
            self._next = next(self._iterator, None)
            self._exhausted = self._next is None
        return self._next

    def _next_item(self) -> Event | LogMessage | None:
        message = self._peek()
        event = self.events[self._applied] if self._applied < len(self.events) else None
        if event is not None and (message is None or event.stamp < timeline_stamp(message)):
            return event
        return message

    def _process(self, item: Event | LogMessage) -> StepResult | None:
        stamp = timeline_stamp(item)
        if stamp > self._cursor:
            self._maybe_snapshot()
            self._diagnostic_tick(stamp)
        self._cursor = max(self._cursor, stamp)
        if isinstance(item, Event):
            self._applied += 1
            self._apply_event(item)
            return None
        self._next = None
        return self._dispatch(item, stamp_of(item.msg))

    def _apply_event(self, event: Event) -> None:
        if event.kind == "initial_pose":
            pose, covariance = event.payload
            self._estimator.set_initial_pose(event.stamp, pose, covariance)
            self._record.record_map_to_odom(event.stamp, published_map_to_odom(self._estimator))
            self._record.seeds.add(event.stamp)
        elif event.kind == "params":
            self._estimator.set_params(event.payload)
            self._params_now = event.payload
        elif event.kind == "global_localization":
            self._estimator.start_global_localization(event.stamp)
        else:
            raise ValueError(f"unknown event kind {event.kind!r}")

    def _dispatch(self, message: LogMessage, stamp: float) -> StepResult:
        update = self._inputs.feed(message, stamp, self._estimator, self._record, self.counts, self.events)
        return StepResult(stamp=stamp, topic=message.topic, update=update)

    def _take_snapshot(self, stamp: float) -> Snapshot:
        lengths = self._record.lengths()
        return Snapshot(stamp, self._estimator.snapshot(), lengths, self._params_now, dict(self.counts))

    def _maybe_snapshot(self) -> None:
        """Called when everything with stamp <= cursor is processed and the next item is later."""
        if not math.isinf(self._cursor) and self._snapshots.due(self._cursor):
            self._snapshots.add(self._take_snapshot(self._cursor))

    def _restore(self, snapshot: Snapshot) -> None:
        self._estimator.restore(snapshot.estimator)  # the protocol: restore copies, a snapshot can be restored again
        self._record.truncate(snapshot.lengths)
        self._params_now = snapshot.params
        self.counts = Counter(snapshot.counts)
        self._cursor = snapshot.stamp
        self._clock = self.start
        self._applied = events_through(self.events, snapshot.stamp)
        self._open_replay(None if math.isinf(snapshot.stamp) else snapshot.stamp)

    def _insert(self, event: Event) -> Event:
        """Put an event on the timeline; snapshots that should contain it are dropped, and a past event replays."""
        self.events.insert(events_through(self.events, event.stamp), event)
        self._snapshots.drop_from(event.stamp)
        if event.stamp < self._cursor:
            self._seek(self.time, force_restore=True)  # already past its place: recompute from before it
        else:
            while isinstance(self._next_item(), Event):  # due now: apply it, so the app sees it at once
                self._process(self._next_item())
        # What was recorded beyond the current state and the remaining snapshots predates the event: drop it.
        self._record.discard_after(self._snapshots.latest_lengths())
        return event

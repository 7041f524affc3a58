"""A replay session: one estimator driven over one log, with the user's actions on the same timeline.

The timeline merges the log's messages (header-stamp order, `prism_loc.io.replay.Replay`) with the user's
events (initial poses, parameter changes, global localization starts), ordered by the rules of
`prism_loc.timeline`, so any replay of the same log, events and seed reproduces the same estimates bit for bit.

Seeking rests on snapshots: every `snapshot_interval` s of log time the session stores the estimator's
`snapshot()` and the lengths of its histories, taken when everything with stamp <= S is processed and
nothing later. `seek(t)` restores the latest snapshot S <= t and resumes with `Replay(start=S)`, whose
contract is to yield exactly the messages of the full replay with stamp > S.

Pure core: no viser, no threads; the app owns the thread and the lock.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState, UpdateResult, full_pose
from prism_loc.backends import backend_spec
from prism_loc.diagnostics import (
    MAX_NEFF_UPDATES,
    DiagnosticsParams,
    DiagnosticStatus,
    DiagnosticTimeline,
    SessionView,
    diagnose,
    status_name,
    tick_times,
)
from prism_loc.errors import UserError
from prism_loc.evaluation.history import History, PoseHistory, StampHistory, UpdateArrays, UpdateHistory
from prism_loc.evaluation.pose3d import compose3d, inverse3d, lift_planar
from prism_loc.evaluation.reference import planar_pose_of, pose_of
from prism_loc.evaluation.snapshots import Snapshot, SnapshotStore
from prism_loc.evaluation.topics import ROLES, OdometrySource, find_odometry, resolve_topics, topics_from_params
from prism_loc.evaluation.trajectory import ScanTrajectory, poses_at_scans
from prism_loc.geometry import compose, inverse
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import LogMessage, Replay, stamp_of
from prism_loc.maps.grid_message import grid_from_message
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.params import validate
from prism_loc.timeline import (
    LOG_POSE_OVERRIDDEN,
    Event,
    StepResult,
    events_through,
    timeline_stamp,
    user_seeded_before,
)

UPDATE_ROLES = ("scan", "points", "gnss")  # inputs whose message may update the filter
SCAN_ROLES = ("scan", "points")  # inputs that get a row in the trajectory
PLANAR = [0, 1, 5]  # x, y, yaw rows of a 6x6 pose covariance (x, y, z, roll, pitch, yaw)
PROGRESS_EVERY = 200  # messages between progress callbacks in run_to_end
# s of log time the replay holds messages to put them in stamp order. Real logs need more than Replay's
# 0.1 s default: in the Olin TurtleBot 4 bag /odom lags its log time by up to 0.32 s, and a 0.1 s window
# drops 92 /tf and /odom messages as late, 0.5 s none.
REORDER_WINDOW = 0.5


class Session:
    """Drives `backend` over the log at `log_path` (see the module docstring for the timeline).

    Topics are found by type unless named in `topics` (role -> topic; roles in `evaluation.topics.ROLES`);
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
    ) -> None:
        if not snapshot_interval > 0:
            raise UserError(f"snapshot_interval: expected a positive number of seconds, got {snapshot_interval!r}")
        self.log_path = str(log_path)
        self.reader = open_log(log_path)
        self.backend = backend
        self._backend = backend_spec(backend)
        self._backend_cls = self._backend.cls
        self.params = params if params is not None else self._backend_cls.Params()
        validate(self.params, source="params")
        topics = dict(topics or {})
        skip = set(topics) | ({"map"} if grid is not None else set())  # map_topic is moot with a map file
        named = {**topics_from_params(self.params, self.reader.index, self.log_path, skip), **topics}
        self.topics = resolve_topics(self.reader.index, named, self.log_path)
        sensors = [role for role in self._backend.inputs if self.topics.get(role) is not None]
        if not any(role in UPDATE_ROLES for role in sensors):
            wanted = " or ".join(ROLES[role][0][0] for role in self._backend.inputs if role in UPDATE_ROLES)
            raise UserError(f"{self.log_path}: no {wanted} topic for backend {backend} to localize with")
        if grid is None and self._backend.map_kind == "point_cloud":
            if self._backend.map_required:
                raise UserError(f"backend {backend} needs a point-cloud map (.pcd); a log's /map is a 2D grid")
            self.grid = None  # this backend also runs without a map
        else:
            self.grid = grid if grid is not None else self._map_from_log()
        self.seed = int(seed)
        self.use_log_initial_pose = use_log_initial_pose
        self.snapshot_interval = float(snapshot_interval)
        self.reorder_window = float(reorder_window)
        odom_frame = getattr(self.params, "odom_frame_id", "odom")  # a backend's frame parameter, if it has one
        try:
            self.odometry: OdometrySource = find_odometry(self.reader, self.topics, self.log_path, odom_frame)
        except UserError:
            if self._backend.needs_odometry:
                raise
            self.odometry = OdometrySource()  # none: the backend publishes map -> base_link itself (IMU + GNSS)
        # /tf_static is latched at the start of a log: fed whole at every restart, so a cold start has the mounts.
        self._static_transforms = self.reader.static_transforms()
        self._roles: dict[str, list[str]] = {}
        # a backend reads only the sensors it declares: an IMU topic costs a laser backend nothing
        for role in ("tf_static", "tf", "odom", "initialpose", "reference", *self._backend.inputs):
            topic = self.topics.get(role)
            if topic is not None and (role != "initialpose" or use_log_initial_pose):
                self._roles.setdefault(topic, []).append(role)
        self.events: list[Event] = []
        self.restart()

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
        pose = np.asarray(pose, dtype=float).reshape(3)
        covariance = np.asarray(covariance, dtype=float).reshape(3, 3)
        stamp = self.time if stamp is None else float(stamp)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(covariance)) and math.isfinite(stamp)):
            raise UserError(
                f"initial pose posted at {stamp:.3f} s (Session.post_initial_pose): pose {pose.tolist()}, "
                f"covariance {covariance.tolist()}; expected finite x, y (m), yaw (rad) and a finite 3 x 3 covariance"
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
        self._updates = UpdateHistory()
        self._odom = PoseHistory()
        self._reference = PoseHistory()
        self._map_to_odom = PoseHistory()
        self._scans = StampHistory()  # header stamps of every sensor message dispatched
        self._seeds = StampHistory()  # stamps at which the filter was given a pose (log /initialpose or the user's)
        self._update_map_to_odom = PoseHistory()  # the map -> odom each filter update published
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
        snapshot = self._snapshots.latest_usable(t, [history.capacity for history in self._histories])
        if force_restore or not (snapshot.stamp <= self._cursor <= t):
            self._restore(snapshot)  # else the current state is already between the snapshot and t
        self.run_until(t)
        self._clock = t

    # --- histories --------------------------------------------------------------------------------------
    @property
    def updates(self) -> list[UpdateResult]:
        """Every filter update so far, in order (do not modify)."""
        return self._updates.items()

    def update_arrays(self) -> UpdateArrays:
        return self._updates.arrays()

    def odometry_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw: the odometry so far, placed in the map through the current map -> odom."""
        stamps, poses = self._odom.arrays()
        state_m2o = self._map_to_odom.latest_at(math.inf)
        if state_m2o is not None:
            poses = compose(state_m2o, poses)
        return np.column_stack([stamps, poses]).reshape(-1, 4)

    def reference_path(self) -> np.ndarray:
        """(K, 4) t, x, y, yaw of the reference topic so far (empty without one)."""
        stamps, poses = self._reference.arrays()
        return np.column_stack([stamps, poses]).reshape(-1, 4)

    def seed_stamps(self) -> np.ndarray:
        """(K,) stamps (s) at which the filter was given a pose so far: the log's /initialpose or the user's seeds."""
        return self._seeds.arrays()

    def reference_poses(self) -> np.ndarray:
        """(K, 8) t, x, y, z, qx, qy, qz, qw of the reference topic so far, its poses as given (empty without one)."""
        return self._reference.path().full_rows()

    def map_to_odom_at(self, t: float) -> np.ndarray | None:
        return self._map_to_odom.latest_at(t)

    def odom_at(self, t: float) -> np.ndarray | None:
        """(3,) odom -> base at t, interpolated from the odometry (held outside its span); None without any."""
        return self._odom.at(t)

    def scan_trajectory(self) -> ScanTrajectory:
        """The pose at every scan so far from the first filter update on, as the TF tree gives it: map -> odom of
        the latest update at or before the scan's stamp (+) odom -> base at that stamp (`evaluation.trajectory`)."""
        if not self.odometry.topic and not self.odometry.parent:
            return self._update_trajectory()  # no odom -> base_link: the estimates themselves, one per update
        path = self._update_map_to_odom.path()
        return poses_at_scans(
            self._scans.arrays(), path.stamps, path.poses, self._odom.path(), path.positions, path.orientations
        )

    def _update_trajectory(self) -> ScanTrajectory:
        """The trajectory of a run without odometry: the filter's full pose at each update (map -> base_link)."""
        u = self.update_arrays()
        n = len(u.stamp)
        zeros = np.zeros((n, 3))
        return ScanTrajectory(
            stamp=np.asarray(u.stamp, dtype=float),
            pose=np.asarray(u.pose, dtype=float).reshape(n, 3),
            map_to_odom=zeros,
            odom=zeros,
            update_index=np.arange(n),
            position=np.asarray(u.position, dtype=float).reshape(n, 3),
            orientation=np.asarray(u.orientation, dtype=float).reshape(n, 4),
        )

    def pose_at(self, t: float) -> np.ndarray | None:
        """(3,) map -> base at t: the map -> odom published then (+) odometry at t; None before an estimate."""
        map_to_odom = self._map_to_odom.latest_at(t)
        odom = self._odom.at(t)
        if map_to_odom is None or odom is None:
            return None
        return compose(map_to_odom, odom)

    def state(self) -> EstimatorState:
        """The estimator's state plus what only the session knows: messages the log reader skipped as unusable
        make an OK a WARN, with their count and the first reason (`skipped_messages`)."""
        state = self._estimator.state()
        skipped = self.skipped_messages()
        state.diagnostics["skipped_messages"] = skipped["count"]
        if skipped["count"]:
            count = skipped["count"]
            first = next(iter(skipped["reasons"].values()), "no reason given")
            note = f"{count} message{'s' if count != 1 else ''} skipped as unusable (first: {first})"
            state.level = "WARN" if state.level == "OK" else state.level
            state.message = f"{state.message}; {note}" if state.message else note
        return state

    def diagnostics(self, now: float | None = None) -> DiagnosticStatus:
        """The seed's diagnostic status (`prism_loc.diagnostics`) at log time `now` (default: the replay clock), from
        what has been processed so far; evaluate's /diagnostics calls it once per second of log time."""
        declared = [r for r in SCAN_ROLES if r in self._backend.inputs]
        # the sensor this run reads: the first declared one whose topic was found (else the first declared)
        role = next((r for r in declared if self.topics.get(r) is not None), declared[0] if declared else None)
        topic = None if role is None else self.topics.get(role)
        recent = self._updates.last(MAX_NEFF_UPDATES)
        last_update = recent[-1].stamp if recent else None
        fractions = np.array([u.ess / u.particle_count if u.particle_count else np.nan for u in recent], dtype=float)
        view = SessionView(
            start=self.start,
            has_map=self.grid is not None or not self._backend.map_required,  # fusion3d also runs without one
            map_given=self.grid is not None,
            input_topic=topic,
            input_kind="cloud" if role == "points" else "scan",
            input_stamps=self._scans.arrays(),
            last_update_stamp=last_update,
            recent_neff_fractions=fractions,
            zero_stamps_dropped=int(self._replay.dropped_zero_stamps.get(topic, 0)) if topic else 0,
        )
        now = self.time if now is None else float(now)
        return diagnose(view, self.state(), now, self.diagnostics_params, status_name(self.backend))

    def diagnostic_timeline(self) -> list[tuple[float, str]]:
        """(tick s, level) at every start + k s the replay has passed, in time order (kept across seeks; ticks from
        an inserted event on are dropped until replayed). At the end of the log, the ticks up to its end too."""
        timeline = self._diagnostic_ticks
        timeline.events_changed(self.events)
        if self.done:
            for k in tick_times(self.start, -math.inf, self.end, timeline.period):
                if k not in timeline.ticks:
                    timeline.record(k, self.diagnostics(timeline.time_of(k)))
        return timeline.levels()

    def skipped_messages(self) -> dict[str, Any]:
        """What the log reader skipped as undecodable or unusable (LogReader.skipped): total `count`, `per_topic`
        counts and the first reason per topic (`reasons`). Counted once per message however often it is read."""
        per_topic = dict(getattr(self.reader, "skipped", {}))
        reasons = dict(getattr(self.reader, "skip_reasons", {}))
        return {"count": int(sum(per_topic.values())), "per_topic": per_topic, "reasons": reasons}

    @property
    def replay_stats(self) -> dict[str, Any]:
        """What the current Replay dropped (zero stamps per topic) and found late; since the last restart/seek."""
        return {
            "dropped_zero_stamps": dict(self._replay.dropped_zero_stamps),
            "late": dict(self._replay.late),
        }

    # --- internals --------------------------------------------------------------------------------------
    def _map_from_log(self) -> OccupancyGrid:
        topic = self.topics["map"]
        if topic is None:
            raise UserError(f"{self.log_path}: no map given and the log has no nav_msgs/msg/OccupancyGrid topic")
        for message in self.reader.messages([topic]):
            return grid_from_message(message.msg, topic=f"{self.log_path}: map topic {topic}")
        reason = getattr(self.reader, "skip_reasons", {}).get(topic)
        if reason:
            raise UserError(f"{self.log_path}: map topic {topic} has no usable message ({reason})")
        raise UserError(f"{self.log_path}: topic {topic} holds no message to take the map from")

    def _open_replay(self, start: float | None) -> None:
        self._replay = Replay(self.reader, list(self._roles), start=start, reorder_window=self.reorder_window)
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
            self._record_map_to_odom(event.stamp)
            self._seeds.add(event.stamp)
        elif event.kind == "params":
            self._estimator.set_params(event.payload)
            self._params_now = event.payload
        elif event.kind == "global_localization":
            self._estimator.start_global_localization(event.stamp)
        else:
            raise ValueError(f"unknown event kind {event.kind!r}")

    def _dispatch(self, message: LogMessage, stamp: float) -> StepResult:
        msg = message.msg
        update = None
        self.counts[message.topic] += 1
        for role in self._roles[message.topic]:
            if role in ("tf", "tf_static"):
                for transform in msg.transforms:
                    self._estimator.add_transform(transform, static=role == "tf_static")
                    if self.odometry.matches(transform):
                        self._odom.add(transform.stamp, planar_pose_of(transform))
            elif role == "odom":
                self._estimator.add_odometry(msg)
                if self.odometry.topic == message.topic:
                    self._odom.add(stamp, planar_pose_of(msg))
            elif role == "initialpose":
                if user_seeded_before(self.events, stamp):
                    self.counts[LOG_POSE_OVERRIDDEN] += 1
                    continue
                covariance = np.asarray(msg.covariance, dtype=float).reshape(6, 6)[np.ix_(PLANAR, PLANAR)]
                self._estimator.set_initial_pose(stamp, planar_pose_of(msg), covariance)
                self._record_map_to_odom(stamp)
                self._seeds.add(stamp)
            elif role == "reference":
                self._reference.add(stamp, planar_pose_of(msg), *pose_of(msg))
            elif role == "scan":
                update = self._estimator.add_scan(msg)
            elif role == "points":
                update = self._estimator.add_point_cloud(msg)
            elif role == "imu":
                self._estimator.add_imu(msg)  # propagation only: a filter update comes with a scan or fix
            elif role == "gnss":
                update = self._estimator.add_gnss(msg)
        roles = self._roles[message.topic]
        if any(role in UPDATE_ROLES for role in roles):
            if any(role in SCAN_ROLES for role in roles):
                self._scans.add(stamp)  # a trajectory row per scan, not per GNSS fix
            if update is None:
                self.counts["sensor messages without update"] += 1
            else:
                self._updates.append(update)
                map_to_odom = self._record_map_to_odom(update.stamp, update.pose)
                if map_to_odom is not None:
                    self._update_map_to_odom.add(update.stamp, map_to_odom, *self._full_map_to_odom(update))
        return StepResult(stamp=stamp, topic=message.topic, update=update)

    def _record_map_to_odom(self, stamp: float, pose: np.ndarray | None = None) -> np.ndarray | None:
        """Keep the map -> odom the estimator publishes from `stamp` on (for pose_at and the odometry path)."""
        map_to_odom = self._estimator.state().map_to_odom
        if map_to_odom is None and pose is not None and len(self._odom):
            map_to_odom = compose(pose, inverse(self._odom.at(stamp)))
        if map_to_odom is not None:
            self._map_to_odom.add(stamp, map_to_odom)
        return map_to_odom

    def _full_map_to_odom(self, update: UpdateResult) -> tuple[np.ndarray | None, np.ndarray | None]:
        """A 3D backend's map -> odom as the full transform it publishes: its full pose at the update (*) the
        inverse of odom -> base_link there (planar wheel odometry, z = 0). (None, None) for a planar update, whose
        map -> odom is the planar one `_record_map_to_odom` keeps, or without odometry."""
        if update.position is None and update.orientation is None:
            return None, None
        odom = self._odom.at(update.stamp)
        if odom is None:
            return None, None
        position, orientation, _ = full_pose(update.pose, update.covariance, update.position, update.orientation)
        return compose3d(position, orientation, *inverse3d(*lift_planar(odom)))

    @property
    def _histories(self) -> tuple[History, ...]:
        return (
            self._updates,
            self._odom,
            self._reference,
            self._map_to_odom,
            self._scans,
            self._update_map_to_odom,
            self._seeds,
        )

    def _take_snapshot(self, stamp: float) -> Snapshot:
        lengths = tuple(len(history) for history in self._histories)
        return Snapshot(stamp, self._estimator.snapshot(), lengths, self._params_now, dict(self.counts))

    def _diagnostic_tick(self, stamp: float) -> None:
        """Every tick in (cursor, stamp]: its status sees every message stamped before it."""
        timeline = self._diagnostic_ticks
        ticks = tick_times(self.start, self._cursor, stamp, timeline.period)
        if len(ticks):
            timeline.events_changed(self.events)
            for k in ticks:
                timeline.record(k, self.diagnostics(timeline.time_of(k)))

    def _maybe_snapshot(self) -> None:
        """Called when everything with stamp <= cursor is processed and the next item is later."""
        if not math.isinf(self._cursor) and self._snapshots.due(self._cursor):
            self._snapshots.add(self._take_snapshot(self._cursor))

    def _restore(self, snapshot: Snapshot) -> None:
        self._estimator.restore(snapshot.estimator)  # the protocol: restore copies, a snapshot can be restored again
        for history, length in zip(self._histories, snapshot.lengths, strict=True):
            history.truncate(length)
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
        for history, kept in zip(self._histories, self._snapshots.latest_lengths(), strict=True):
            history.discard_after(max(len(history), kept))
        return event

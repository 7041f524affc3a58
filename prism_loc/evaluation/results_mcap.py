"""localization.mcap: an evaluate run's results as the ROS 2 topics a localization node publishes, so ros2 bag,
Foxglove and rosbags open them beside the log (`Ros2McapWriter`: ros2msg schemas, CDR).

- /amcl_pose (geometry_msgs/PoseWithCovarianceStamped, global frame): the full pose and its 6 x 6 covariance at
  every filter update (a planar backend's: z = 0, its 3 x 3 in the x y yaw rows, as nav2_amcl publishes it);
- /tf (tf2_msgs/TFMessage): global -> odom at every update, as the backend reports it; global -> base when it
  reports none;
- /particle_cloud (nav2_msgs/ParticleCloud) at every update of a backend whose state has particles (decimated by
  powers of two only past `PARTICLE_BUDGET_BYTES`, see `ResultsRecorder`);
- /odometry/filtered (nav_msgs/Odometry) at every update whose state carries a `twist` ((6,) vx vy vz wx wy wz
  in the base frame, m/s and rad/s, with an optional (6, 6) `twist_covariance`), as robot_localization publishes;
- /diagnostics (diagnostic_msgs/DiagnosticArray) at 1 Hz of log time, start + k s for k = 0 .. floor(duration):
  one status, the seed's (`Session.diagnostics`: "prism_loc: localization" for the MCL backends, "prism_loc_fusion:
  fusion" for fusion3d), with its level, message and values, as the studio's diagnostics panel shows it;
- /relocalization/candidates (geometry_msgs/PoseArray) at every change of the global-localization candidates
  (an empty array when they are dropped), when global localization ran.
Log time = header stamp. The poses come from the session's histories; what they do not keep (particles,
map -> odom as reported, candidates, diagnostics) the recorder takes from the state during the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc import messages as m
from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.diagnostics import bounded_gap
from prism_loc.evaluation.pose3d import compose3d, inverse3d, lift_planar
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.ros_dicts import diagnostic_array_dict, particle_cloud_dict, pose_array_dict
from prism_loc.replay.timeline import StepResult

DIAGNOSTIC_NAME = "prism_loc: localization"
DIAGNOSTIC_PERIOD = 1.0  # s of log time
PARTICLE_BUDGET_BYTES = 256 * 2**20  # particles held for /particle_cloud: 8M at 32 B (x, y, yaw, weight float64)
SENSOR_ROLES = ("scan", "points", "gnss")  # whose messages may change the relocalization candidates
TOPICS = {
    "pose": "/amcl_pose",
    "tf": "/tf",
    "particles": "/particle_cloud",
    "odometry": "/odometry/filtered",
    "diagnostics": "/diagnostics",
    "candidates": "/relocalization/candidates",
}


@dataclass
class _UpdateRecord:
    stamp: float  # s
    map_to_odom: np.ndarray | None  # (3,) as the backend reported it; None: it reports none
    twist: np.ndarray | None  # (6,) base frame
    twist_covariance: np.ndarray | None  # (6, 6)


class ResultsRecorder:
    """Call `after_step(result)` after each `Session.step()` of a run, then `finish()` at its end.

    The state is read after a filter update, after a sensor message (candidates change while relocalization
    verifies, without updates) and once per diagnostics tick, never after TF or odometry. Particles are kept for
    every update until they pass `particle_budget_bytes`; then every other kept cloud is dropped and the stride
    doubles (clouds of updates 0, s, 2s, ...), so a long log keeps evenly spaced clouds in bounded memory.
    """

    def __init__(self, session: Any, particle_budget_bytes: int = PARTICLE_BUDGET_BYTES) -> None:
        self.session = session
        self.budget = int(particle_budget_bytes)
        self._sensor_topics = {session.topics.get(role) for role in SENSOR_ROLES} - {None}
        self.updates: list[_UpdateRecord] = []
        self.clouds: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # (update index, stamp, (N, 3), (N,))
        self.cloud_stride = 1
        self._cloud_bytes = 0
        self.candidates: list[tuple[float, np.ndarray]] = []  # (stamp, (K, 3)) at each change
        self._last_candidates: np.ndarray | None = None
        self.diagnostics: list[tuple[float, str, str, str, dict[str, Any]]] = []  # (tick, name, level, message, values)
        self._ticks = int(math.floor(max(session.duration, 0.0) / DIAGNOSTIC_PERIOD)) + 1
        self._next_k = 0  # the next tick start + k s not yet passed (the middle of a long gap is left out)

    def after_step(self, result: StepResult) -> None:
        if self._next_tick() is not None and result.stamp >= self._next_tick():
            self._diagnose(result.stamp)
        if result.update is None and result.topic not in self._sensor_topics:
            return
        state = self.session.estimator.state()
        if result.update is not None:
            self._record_update(result.update, state)
        self._record_candidates(result.stamp, state)

    def finish(self) -> None:
        """Ticks after the last message processed (up to the log's end) get the final state."""
        self._diagnose(math.inf)

    def _next_tick(self) -> float | None:
        k = self._next_k
        return None if k >= self._ticks else self.session.start + k * DIAGNOSTIC_PERIOD

    def _diagnose(self, stamp: float) -> None:
        """The seed's status (`Session.diagnostics`, the source the studio's panel shows) at the ticks up to
        `stamp`, from what the replay had processed by then; of a gap longer than MAX_GAP_TICKS s its first ticks
        and its last (`bounded_gap`), so a log whose clock spans years costs what its messages cost."""
        last = self._ticks - 1
        if math.isfinite(stamp):
            last = min(last, math.floor((stamp - self.session.start) / DIAGNOSTIC_PERIOD))
        for k in bounded_gap(range(self._next_k, last + 1)):
            tick = self.session.start + k * DIAGNOSTIC_PERIOD
            status = self.session.diagnostics(now=min(tick, self.session.end))
            self.diagnostics.append((tick, status.name, status.level, status.message, dict(status.values)))
        self._next_k = max(self._next_k, last + 1)

    def _record_update(self, update: UpdateResult, state: EstimatorState) -> None:
        twist = getattr(state, "twist", None)
        twist_covariance = getattr(state, "twist_covariance", None)
        self.updates.append(
            _UpdateRecord(
                update.stamp,
                None if state.map_to_odom is None else np.array(state.map_to_odom, dtype=float),
                None if twist is None else np.asarray(twist, dtype=float).reshape(6),
                None if twist_covariance is None else np.asarray(twist_covariance, dtype=float).reshape(6, 6),
            )
        )
        index = len(self.updates) - 1
        if state.particles is None or index % self.cloud_stride:
            return
        particles = np.array(state.particles, dtype=float).reshape(-1, 3)
        weights = np.array(state.weights, dtype=float).reshape(-1)
        self.clouds.append((index, update.stamp, particles, weights))
        self._cloud_bytes += particles.nbytes + weights.nbytes
        while self._cloud_bytes > self.budget and len(self.clouds) > 1:
            self.cloud_stride *= 2
            self.clouds = [c for c in self.clouds if c[0] % self.cloud_stride == 0]
            self._cloud_bytes = sum(c[2].nbytes + c[3].nbytes for c in self.clouds)

    def _record_candidates(self, stamp: float, state: EstimatorState) -> None:
        candidates = state.candidates
        if candidates is None and self._last_candidates is None:
            return
        now = np.zeros((0, 3)) if candidates is None else np.array(candidates, dtype=float).reshape(-1, 3)
        if self._last_candidates is None or not np.array_equal(now, self._last_candidates):
            self.candidates.append((stamp, now))
            self._last_candidates = now


def write_results_mcap(path: str | Path, session: Any, recorder: ResultsRecorder) -> dict[str, int]:
    """Write localization.mcap from `session`'s histories and what `recorder` took during its run; returns the
    messages written per topic."""
    params = session.params
    frames = (
        getattr(params, "global_frame_id", "map"),
        getattr(params, "odom_frame_id", "odom"),
        getattr(params, "base_frame_id", "base_link"),
    )
    updates, results = session.update_arrays(), session.updates
    if len(updates) != len(recorder.updates):
        raise ValueError(f"{len(recorder.updates)} updates recorded, the session has {len(updates)}: seeked?")
    # (log time, order among equal times, topic, ROS type of a dict message or None for a dataclass, message)
    out: list[tuple[float, int, str, str | None, Any]] = []
    for k, record in enumerate(recorder.updates):
        stamp, position, orientation = record.stamp, updates.position[k], updates.orientation[k]
        full = results[k].position is not None or results[k].orientation is not None
        out.append((stamp, 0, TOPICS["tf"], None, _transform(session, record, position, orientation, full, frames)))
        covariance = updates.pose_covariance[k]
        pose = m.PoseWithCovarianceStamped(stamp, frames[0], position, orientation, covariance)
        out.append((stamp, 1, TOPICS["pose"], None, pose))
        if record.twist is not None:
            twist_covariance = np.zeros((6, 6)) if record.twist_covariance is None else record.twist_covariance
            linear, angular = record.twist[:3], record.twist[3:]
            odometry = m.Odometry(
                stamp, frames[0], frames[2], position, orientation, covariance, linear, angular, twist_covariance
            )
            out.append((stamp, 3, TOPICS["odometry"], None, odometry))
    for _, stamp, particles, weights in recorder.clouds:
        cloud = particle_cloud_dict(stamp, frames[0], particles, weights)
        out.append((stamp, 2, TOPICS["particles"], "nav2_msgs/msg/ParticleCloud", cloud))
    for stamp, poses in recorder.candidates:
        candidates = pose_array_dict(stamp, frames[0], poses)
        out.append((stamp, 4, TOPICS["candidates"], "geometry_msgs/msg/PoseArray", candidates))
    for tick, name, level, message, values in recorder.diagnostics:
        array = diagnostic_array_dict(tick, name, level, message, values)
        out.append((tick, 5, TOPICS["diagnostics"], "diagnostic_msgs/msg/DiagnosticArray", array))
    out.sort(key=lambda item: (item[0], item[1]))  # stable: each topic's messages keep their order
    with Ros2McapWriter(path) as writer:
        for stamp, _, topic, ros_type, msg in out:
            if ros_type is None:
                writer.write(topic, msg, log_time=stamp)
            else:
                writer.write_dict(topic, ros_type, msg, stamp)
        return dict(writer.counts)


def _transform(
    session: Any,
    record: _UpdateRecord,
    position: np.ndarray,
    orientation: np.ndarray,
    full: bool,
    frames: tuple[str, str, str],
) -> m.TFMessage:
    """global -> odom as the backend reported it at the update; a 3D (`full`) update's as the full transform its
    pose (*) the inverse of planar odom -> base there gives (as `Session` keeps it); global -> base without one."""
    stamp = record.stamp
    if record.map_to_odom is None:
        return m.TFMessage([m.Transform(stamp, frames[0], frames[2], position, orientation)], static=False)
    translation, rotation = lift_planar(record.map_to_odom)
    odom = session.odom_at(stamp)
    if full and odom is not None:
        translation, rotation = compose3d(position, orientation, *inverse3d(*lift_planar(odom)))
    return m.TFMessage([m.Transform(stamp, frames[0], frames[1], translation, rotation)], static=False)

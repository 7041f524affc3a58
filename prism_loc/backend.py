"""The one protocol between an estimator core and whoever drives it (the replay session, the app).

The app never checks an estimator's type: it draws what `EstimatorState` carries (each field may be
None when a backend has nothing of that kind) and builds its tuning panel from `spec(Params)`.

Poses: every backend reports the planar view (`pose` x y yaw, `covariance` 3 x 3) and may report the full
pose (`position` (3,) m, `orientation` (4,) x y z w, `pose_covariance` (6, 6) over x y z roll pitch yaw in ROS
order). `full_pose(...)` gives the full one either way: a planar backend's is z = 0, roll = pitch = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from prism_loc.messages import LaserScan, Odometry, PointCloud, Transform


@dataclass
class EstimatorState:
    """A snapshot of what an estimator knows, as plain arrays (map frame, m and rad)."""

    stamp: float | None = None  # s, stamp of the last input that changed the estimate
    initialized: bool = False
    pose: np.ndarray | None = None  # (3,) map -> base_link, x y yaw
    covariance: np.ndarray | None = None  # (3, 3) over x, y, yaw
    position: np.ndarray | None = None  # (3,) m, map -> base_link; None: the planar pose with z = 0
    orientation: np.ndarray | None = None  # (4,) x y z w; None: yaw only
    pose_covariance: np.ndarray | None = None  # (6, 6) x y z roll pitch yaw (ROS order); None: from `covariance`
    twist: np.ndarray | None = None  # (6,) vx vy vz wx wy wz in base_link (m/s, rad/s); None: not estimated
    twist_covariance: np.ndarray | None = None  # (6, 6)
    map_to_odom: np.ndarray | None = None  # (3,)
    particles: np.ndarray | None = None  # (N, 3)
    weights: np.ndarray | None = None  # (N,), sum 1
    scan_points: np.ndarray | None = None  # (M, 2) endpoints of the last scan used, at the estimate, map frame
    candidates: np.ndarray | None = None  # (K, 3) global-relocalization candidates
    candidate_scores: np.ndarray | None = None  # (K,)
    candidate_posteriors: np.ndarray | None = None  # (K,)
    # "searching", "pending: waiting for motion", "verifying k/n", "committed" or "ambiguous"
    relocalization: str | None = None
    level: str = "OK"  # "OK", "WARN" or "ERROR"
    message: str = ""
    # ess, particle_count, cov_trace_xy, yaw_var, update_ms, ...
    diagnostics: dict[str, float] = field(default_factory=dict)
    # What else the backend can show, as plain arrays by kind (the studio has one layer per kind):
    # "cloud": {"points" (M, 3) map frame, "values" (M,) in [0, 1]} the last scan at the estimate, scored;
    # "ellipsoids": {"means" (V, 3), "covariances" (V, 3, 3), "values" (V,)} e.g. NDT voxels near the robot;
    # "ground": {"origin" (2,) m, "cell" m, "heights" (H, W) m, row 0 at the origin, NaN unknown} the surface a
    # 3D backend puts its robot on (clicks to seed the pose land on it);
    # "projection": {"origin" (2,) m, "resolution" m, "occupancy" (H, W) int8 (100 structure in the band, 0 ground
    # the sensor may stand on, -1 unknown; row 0 at the origin), "band" (2,) m above the ground} the grid a 3D global
    # search branches and bounds on (prism_loc.global3d.projection), once built;
    # "candidates3d": {"transforms" (K, 4, 4) map <- base, "posteriors" (K,), "scan" (S, 3) float32 base frame, once
    # there are hypotheses} a 3D global search's hypotheses and the last scan it saw, S <= 2000 (every n-th point);
    # "markers": {"points" (F, 3), "values" (F,) 1 accepted, 0 rejected} e.g. the recent GNSS fixes;
    # "track": {"points" (T, 3)} a measured path through such points, e.g. every GNSS fix, drawn as a polyline.
    # "raw_scan": {"points" (M, 2) odom frame} before any pose, the last scan's endpoints at the odometry pose;
    # "raw_cloud": {"points" (M, 3) float32 m, "frame" str} before any pose, a 3D backend's last cloud as received
    # in the odom frame, else base_link or the sensor's own frame at the origin (prism_loc.cloud.raw_view).
    drawables: dict[str, Any] = field(default_factory=dict)
    # What the backend recorded over time, by kind (the studio plots the columns it knows): each a copy of an
    # `evaluation.history.Record` (its `arrays()`: column -> (K,), "stamp" in s first), copied in O(chunk), built
    # into arrays by the reader. fusion3d: "gnss" and "ndt", one row per correction (mahalanobis_squared, threshold
    # (chi-square at gate_probability), dof, accepted, forced); "filter", sampled in filter time (accel_bias_* m/s^2,
    # gyro_bias_* rad/s, seconds_since_*_correction s: the sawtooth's envelope, fusion3d's `_sample`).
    series: dict[str, Any] = field(default_factory=dict)


@dataclass
class UpdateResult:
    """What one filter update did, for metrics and the trajectory."""

    stamp: float  # s, the scan's header stamp
    pose: np.ndarray  # (3,) map -> base_link at `stamp`
    covariance: np.ndarray  # (3, 3)
    particle_count: int
    ess: float
    update_ms: float  # motion + sensor + resample, decode excluded
    position: np.ndarray | None = None  # (3,) m; None: planar (z = 0)
    orientation: np.ndarray | None = None  # (4,) x y z w; None: from the pose's yaw
    pose_covariance: np.ndarray | None = None  # (6, 6) ROS order; None: from `covariance`


PLANAR_ROWS = (0, 1, 5)  # x, y, yaw in a 6 x 6 pose covariance (x, y, z, roll, pitch, yaw)


def full_pose(
    pose: np.ndarray,
    covariance: np.ndarray | None,
    position: np.ndarray | None = None,
    orientation: np.ndarray | None = None,
    pose_covariance: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position (3,), orientation (4,) x y z w, covariance (6, 6)) from a state or update result's fields.

    A planar backend leaves the 3D fields None: z = 0, roll = pitch = 0, and its 3 x 3 covariance fills the
    x y yaw rows of the 6 x 6 (the others zero), as nav2_amcl publishes its PoseWithCovarianceStamped.
    """
    pose = np.asarray(pose, dtype=float)
    if position is None:
        position = np.array([pose[0], pose[1], 0.0])
    if orientation is None:
        half = 0.5 * float(pose[2])
        orientation = np.array([0.0, 0.0, np.sin(half), np.cos(half)])
    if pose_covariance is None:
        pose_covariance = np.zeros((6, 6))
        if covariance is not None:
            pose_covariance[np.ix_(PLANAR_ROWS, PLANAR_ROWS)] = np.asarray(covariance, dtype=float)
    return np.asarray(position, dtype=float), np.asarray(orientation, dtype=float), np.asarray(pose_covariance)


class Estimator(Protocol):
    """A localization core. Inputs arrive in stamp order; none of the calls block or draw.

    - `Params` is a frozen dataclass declared with `prism_loc.params.param` (the whole tuning surface).
    - `add_scan` returns an `UpdateResult` when the filter updated, None when it was gated (no motion),
      is waiting for an initial pose, or the TF at the scan's stamp is not available yet.
    - `snapshot()` returns an opaque, deep copy of all state (including the RNG) such that
      `restore(s)` then the same inputs give bit-identical results.
    - Optional: `map_to_odom()` returns `state().map_to_odom` (a copy, or None) without building the rest of the
      state; the session asks for it after every update (`published_map_to_odom`), a whole `state()` copies
      particles and drawables. An estimator without it is asked for `state()`.
    - Optional: `status_state()` returns `state()` without its drawables and series (empty), which the status
      does not read; the session's 1 Hz `diagnostics()` asks for it (`status_state`). Without it, `state()`.
    """

    name: ClassVar[str]
    Params: ClassVar[type]

    def set_params(self, params: Any) -> None: ...

    def set_initial_pose(self, stamp: float, pose: np.ndarray, covariance: np.ndarray) -> None: ...

    def add_transform(self, transform: Transform, static: bool) -> None: ...

    def add_odometry(self, odometry: Odometry) -> None: ...

    def add_scan(self, scan: LaserScan) -> UpdateResult | None: ...

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None: ...

    def snapshot(self) -> Any: ...

    def restore(self, snapshot: Any) -> None: ...

    def state(self) -> EstimatorState: ...

    def measurement_field(self) -> np.ndarray | None:
        """(H, W) float32 in [0, 1] aligned with the map grid: how well a measurement ending in each cell scores
        under the current parameters, for drawing; the same array object until the parameters change it.
        None when the model has no such field."""
        ...


def published_map_to_odom(estimator: Any) -> np.ndarray | None:
    """The map -> odom (3,) the estimator publishes now: its `map_to_odom()` if it has one, else its state's."""
    cheap = getattr(estimator, "map_to_odom", None)
    return cheap() if callable(cheap) else estimator.state().map_to_odom


def status_state(estimator: Any) -> EstimatorState:
    """What the status reads (`prism_loc.diagnostics.diagnose`): the estimator's `status_state()` if it has one
    (its state without the drawables and series), else its `state()`."""
    cheap = getattr(estimator, "status_state", None)
    return cheap() if callable(cheap) else estimator.state()

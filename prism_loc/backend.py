"""The one protocol between an estimator core and whoever drives it (the replay session, the app).

The app never checks an estimator's type: it draws what `EstimatorState` carries (each field may be
None when a backend has nothing of that kind) and builds its tuning panel from `spec(Params)`.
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


@dataclass
class UpdateResult:
    """What one filter update did, for metrics and the trajectory."""

    stamp: float  # s, the scan's header stamp
    pose: np.ndarray  # (3,) map -> base_link at `stamp`
    covariance: np.ndarray  # (3, 3)
    particle_count: int
    ess: float
    update_ms: float  # motion + sensor + resample, decode excluded


class Estimator(Protocol):
    """A localization core. Inputs arrive in stamp order; none of the calls block or draw.

    - `Params` is a frozen dataclass declared with `prism_loc.params.param` (the whole tuning surface).
    - `add_scan` returns an `UpdateResult` when the filter updated, None when it was gated (no motion),
      is waiting for an initial pose, or the TF at the scan's stamp is not available yet.
    - `snapshot()` returns an opaque, deep copy of all state (including the RNG) such that
      `restore(s)` then the same inputs give bit-identical results.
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

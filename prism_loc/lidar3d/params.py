"""The lidar3d tuning surface: the scan, the NDT pyramid, the acceptance of a registration, the prediction, frames
and the initial pose, one declaration each.

lidar3d is LiDAR-only 6-DoF tracking (hdl_localization with `use_imu: false`, Autoware's ndt_scan_matcher without
a twist source): a constant-velocity prediction, NDT registration from it (prism_loc.ndt.registration, PCL's Newton
settings), the registered pose as the estimate. The defaults were measured on the real handheld scans of
`../shared/data/balm-handheld-os0` (2 Hz, turns of up to 35 deg between scans) and kept on the Ouster sample and the
bundled `maps/sample3d` drive; each doc says what it decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.mcl import params as mcl_params
from prism_loc.ndt.registration import NEIGHBOURHOODS

# Changing one of these rebuilds the NDT maps (Lidar3dLocalizer.set_params); GROUND_FIELDS the ground grid.
MAP_FIELDS = ("ndt_resolution", "ndt_coarse_resolution")
GROUND_FIELDS = ("ground_cell_size",)


def _f(default: float, doc: str, group: str, unit: str, low: float, high: float, step: float) -> float:
    return P.param(default, doc=doc, group=group, unit=unit, low=low, high=high, step=step)


def _angle(default: float, doc: str) -> float:
    return P.param(default, doc=doc, group="initial_pose", unit="rad", low=-2 * math.pi, high=2 * math.pi, step=0.01)


@dataclass(frozen=True)
class Lidar3dParams(Relocalization3dParams):
    """PointCloud2 alone against a .pcd map: constant-velocity prediction, coarse-to-fine NDT, a 6-DoF pose.

    The global-localization fields (`bbs_*`, `reloc3d_*`, `global_localization_at_start`) come from the base class.
    """

    # --- scan (prism_loc.cloud, through ndt3d's prepare_cloud)
    scan_leaf_size: float = _f(
        0.3, "Voxel edge of the scan's downsampling before the draw (first point per voxel): evens a lidar's "
        "density, which its near field dominates", "scan", "m", 0.01, 5.0, 0.01,
    )  # fmt: skip
    # 2000 as fusion3d: a margin, not a need so far: 1000 gave the same worst error on the handheld scans (0.045 m
    # against the reference) and 500 the same on maps/sample3d (within 1 mm), at half / a quarter of the time.
    scan_points: int = P.param(
        2000, doc="At most this many scan points registered (a seeded draw after the downsampling)", group="scan",
        unit="points", low=50, high=100_000, step=50,
    )  # fmt: skip
    scan_min_range: float = _f(
        0.5, "Scan points closer to the sensor are dropped (the body, the hand holding it)", "scan", "m", 0.0, 100.0,
        0.1,
    )  # fmt: skip
    # 100 m: outdoors only the farthest, sparsest returns are cropped, indoors (the handheld scans) nothing
    scan_max_range: float = _f(100.0, "Scan points farther from the sensor are dropped", "scan", "m", 0.1, 1000.0, 0.5)
    deskew_cloud: bool = P.param(
        True, doc="Move each point to the base pose at the cloud's stamp with the constant-velocity twist (needs "
        "per-point times; a deskewed log has none and is used as it is)", group="scan",
    )  # fmt: skip
    # --- NDT (Magnusson 2009 ch. 6; prism_loc.ndt)
    ndt_resolution: float = _f(
        1.0, "Voxel edge of the fine NDT map, the one the pose comes from (PCL's and hdl_localization's 1.0)",
        "ndt", "m", 0.1, 20.0, 0.05,
    )  # fmt: skip
    # 2 m first (Autoware's ndt_scan_matcher default resolution; coarse-to-fine as multi-layered NDT, Ulas and
    # Temeltas 2013): the handheld scans' constant-velocity predictions are up to 0.33 m / 36 deg off, and from them
    # 1 m alone converged wrongly on 2 of 22 scans, 2 m then 1 m on none (the same 0.045 m / 0.13 deg worst error).
    ndt_coarse_resolution: float = _f(
        2.0, "Voxel edge of a coarser NDT map registered first, whose wider basin takes a poor prediction; the fine "
        "one starts from its result (0: fine map only)", "ndt", "m", 0.0, 20.0, 0.1,
    )  # fmt: skip
    ndt_neighbours: int = P.param(
        7, doc="Map voxels each scan point is scored against: 7 = its own and the 6 face neighbours (ndt_omp DIRECT7), "
        "27 = those whose mean is within one resolution (PCL's radius search, ~1.6x slower), 1 = its own (DIRECT1)",
        group="ndt", unit="voxels", low=1, high=27, step=1,
    )  # fmt: skip
    ndt_max_iterations: int = P.param(
        35, doc="Newton iterations at most per resolution (PCL's maximum_iterations); a fine registration that did "
        "not converge within them is refused", group="ndt", unit="iterations", low=1, high=1000, step=1,
    )  # fmt: skip
    ndt_transformation_epsilon: float = _f(
        0.001, "Converged when a Newton step is shorter than this, a norm over m and rad (PCL's 0.01 stops up to "
        "0.04 rad short of the optimum, see fusion3d's ndt_transformation_epsilon)", "ndt", "m | rad", 1e-6, 0.1,
        1e-4,
    )  # fmt: skip
    # 0.6: correct registrations score 0.91-0.98 per point on the handheld scans, 0.77-0.80 on the Ouster sample,
    # 1.15-1.22 on maps/sample3d (above 1: a point scores in several of its 7 voxels); the two wrong optima the 1 m
    # map alone fell into on the handheld scans (0.6 m / 30 deg off) scored 0.41 and 0.50. fusion3d's 0.3 took them.
    ndt_min_score: float = _f(
        0.6, "A registration whose score per point, over the best a point can score (-d1, Magnusson 2009 eq. 6.8), "
        "is below this is refused: the pose is then the prediction", "ndt", "per point", 0.0, 10.0, 0.01,
    )  # fmt: skip
    # 40: on the handheld scans the 3D position error against the reference is then a median 0.76 of the reported
    # sqrt(trace) of the position covariance (0.92 for a consistent Gaussian), the reference's own few cm included;
    # the Laplace covariance of 2000 independent points (N / 1) gave sd 4 mm against errors of 3-4 cm.
    ndt_independent_points: float = _f(
        40.0, "The registration's Laplace covariance takes every point as independent and shrinks as 1 / N; it is "
        "reported scaled by N / this, as if this many points were independent", "ndt", "points", 1.0, 100_000.0, 1.0,
    )  # fmt: skip
    # --- prediction (constant velocity between scans)
    prediction_position_std: float = _f(
        0.7, "How far the constant-velocity prediction may be off per second predicted, added to the covariance of "
        "a refused scan (the handheld scans: up to 0.33 m in 0.5 s)", "prediction", "m/s", 0.0, 100.0, 0.01,
    )  # fmt: skip
    prediction_rotation_std: float = _f(
        1.2, "The same for the attitude (the handheld scans: up to 36 deg in 0.5 s)", "prediction", "rad/s", 0.0,
        100.0, 0.01,
    )  # fmt: skip
    # 3, a judgement rather than a measurement: one or two refused scans (0.2 s at 10 Hz, 1 s at 2 Hz) are bridged by
    # the prediction; a third in a row says the prediction has most likely left the basin, and the velocity with it.
    max_refused_scans: int = P.param(
        3, doc="After this many refused registrations in a row the tracker says it is lost (ERROR), drops its "
        "velocity and registers each scan from the last accepted pose until one is accepted or a new seed comes",
        group="prediction", unit="scans", low=1, high=1000, step=1,
    )  # fmt: skip
    # --- ground (z, roll, pitch of a planar seed: a click, RViz's 2D Pose Estimate)
    # 1 m, not ndt3d's 0.5: only a seed stands on it, and filling the holes of a sparse outdoor map costs with the
    # cells (the Ouster sample's 500 m x 130 m map: 60 s at 0.5 m, 7 s at 1 m on this loaded machine)
    ground_cell_size: float = _f(
        1.0, "Cell of the ground grid fitted to the map's lowest points, which gives a planar seed its z, roll and "
        "pitch (ndt3d's GroundGrid)", "ground", "m", 0.1, 10.0, 0.05,
    )  # fmt: skip
    base_height: float = _f(
        0.0, "Height of base_link above the ground for a planar seed (0: at the wheels' contact; a handheld "
        "sensor's frame is ~1.5 m up)", "ground", "m", -5.0, 5.0, 0.01,
    )  # fmt: skip
    # --- frames
    base_frame_id: str = P.param(
        "base_link", doc="The body frame whose pose is estimated; a cloud frame with no TF to it is taken as it",
        group="frames",
    )  # fmt: skip
    odom_frame_id: str = P.param(
        "odom", doc="With an odom -> base_link TF in the log, map -> odom is reported (REP-105); without, "
        "map -> base_link", group="frames",
    )  # fmt: skip
    global_frame_id: str = mcl_params.global_frame_id()
    # --- initial pose (all six: the parameters are the 6-DoF seed; a planar seed takes z, roll, pitch from the ground)
    set_initial_pose: bool = mcl_params.set_initial_pose()
    initial_pose_x: float = mcl_params.initial_pose_x()
    initial_pose_y: float = mcl_params.initial_pose_y()
    initial_pose_z: float = mcl_params.initial_pose_z("Initial z in the map (m)")
    initial_pose_roll: float = _angle(0.0, "Initial roll in the map")
    initial_pose_pitch: float = _angle(0.0, "Initial pitch in the map")
    initial_pose_yaw: float = mcl_params.initial_pose_yaw()
    initial_std_x: float = mcl_params.initial_std_x()
    initial_std_y: float = mcl_params.initial_std_y()
    initial_std_yaw: float = mcl_params.initial_std_yaw()

    def __post_init__(self) -> None:
        super().__post_init__()  # per-field ranges (also for direct construction), the search's height band
        if self.ndt_neighbours not in NEIGHBOURHOODS:
            raise UserError(f"Lidar3dParams: ndt_neighbours {self.ndt_neighbours}: expected 1, 7 or 27")
        if self.scan_max_range <= self.scan_min_range:
            raise UserError(
                f"Lidar3dParams: scan_max_range ({self.scan_max_range}) must exceed scan_min_range "
                f"({self.scan_min_range})"
            )
        if 0.0 < self.ndt_coarse_resolution <= self.ndt_resolution:
            raise UserError(
                f"Lidar3dParams: ndt_coarse_resolution ({self.ndt_coarse_resolution}) must exceed ndt_resolution "
                f"({self.ndt_resolution}), or be 0 (no coarse stage)"
            )


def load_lidar3d_params(path: str | Path) -> Lidar3dParams:
    """Our `backend: lidar3d` parameter file (`backend: lidar3d` + `params: {...}`)."""
    return P.load_yaml(Lidar3dParams, path, backend="lidar3d")

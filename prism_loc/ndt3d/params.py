"""The ndt3d tuning surface: laser2d's MCL parameters under the same names, plus the NDT and cloud ones.

NDT-MCL (Saarinen et al., "Normal distributions transform Monte-Carlo localization (NDT-MCL)", IROS 2013) is
planar MCL whose sensor model is the NDT score of the 3D scan against an NDT map of the point cloud. The particle
filter's parameters (particles, KLD, alphas, update gates, recovery, initial pose, frames) are laser2d's, declared
once in `prism_loc.mcl.params` (nav2_amcl's names), so a user who tunes one backend finds the same knobs in the
other; where a default differs from laser2d's (the particle counts, alpha5, the base frame) the reason is beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.mcl import params as mcl_params

# Changing one of these rebuilds the NDT map; GROUND_FIELDS the ground grid (Ndt3dLocalizer.set_params).
MAP_FIELDS = ("ndt_resolution", "ndt_min_points_per_voxel", "ndt_eigen_ratio")
GROUND_FIELDS = ("ground_cell_size",)


# Not laser2d's (nav2's) 0.2: the tempered NDT likelihood pulls the cloud in less per update than laser2d's beams do,
# and 0.2 spreads it by 0.11 m (trans std sqrt(0.2) x 0.25 m) per gated step. On the drive of
# tests/test_ndt3d_localizer.py (2 % odometry scale error, 0.02 rad/s yaw bias) 0.2 gives 0.06-0.085 m mean and
# 0.13-0.28 m max 3D error over three seeds, 0.05 gives 0.035-0.045 m mean and 0.08-0.11 m max.
ALPHA_DEFAULT = 0.05


def _length(default: float, doc: str, group: str, low: float, high: float, step: float) -> float:
    return P.param(default, doc=doc, group=group, unit="m", low=low, high=high, step=step)


@dataclass(frozen=True)
class Ndt3dParams(Relocalization3dParams):
    """NDT-MCL over a .pcd map: planar particles (x, y, yaw), z / roll / pitch from the map's ground.

    The global-localization fields (`bbs_*`, `reloc3d_*`, `global_localization_at_start`) come from the base class.
    """

    # --- motion (the shared odometry models of prism_loc.mcl.motion; Thrun et al. table 5.6)
    rot_noise_from_rot: float = mcl_params.alpha("alpha1", ALPHA_DEFAULT, against_nav2=False)
    rot_noise_from_trans: float = mcl_params.alpha("alpha2", ALPHA_DEFAULT, against_nav2=False)
    trans_noise_from_trans: float = mcl_params.alpha("alpha3", ALPHA_DEFAULT, against_nav2=False)
    trans_noise_from_rot: float = mcl_params.alpha("alpha4", ALPHA_DEFAULT, against_nav2=False)
    strafe_noise_from_trans: float = mcl_params.alpha("alpha5", ALPHA_DEFAULT, against_nav2=False)
    robot_model_type: str = mcl_params.robot_model_type()
    # --- NDT map (Magnusson 2009 ch. 6; prism_loc.ndt)
    ndt_resolution: float = _length(1.0, "Edge of the NDT map's voxels", "ndt", 0.1, 20.0, 0.05)
    ndt_min_points_per_voxel: int = P.param(
        6,
        doc="Fewest map points a voxel needs to keep its normal distribution (PCL's min_points_per_voxel)",
        group="ndt",
        low=3,
        high=1000,
        step=1,
    )
    ndt_eigen_ratio: float = P.param(
        0.01,
        doc="Smallest covariance eigenvalue as a fraction of the largest (Magnusson 2009 sec. 6.2; PCL 0.01)",
        group="ndt",
        low=0.0001,
        high=1.0,
        step=0.0001,
    )
    ndt_outlier_ratio: float = P.param(
        0.55,
        doc="Expected fraction of scan points no voxel explains: the uniform part of the score (Magnusson eq. 6.8)",
        group="ndt",
        low=0.0,
        high=0.99,
        step=0.01,
    )
    # Tempering (Saarinen et al. weight a particle by the scan's score; the points are far from independent, as
    # neighbouring beams see the same surface): log w += likelihood_temperature * score, the score summing about
    # 0..2.2 per point at 1 m voxels (-d1 of eq. 6.8). At 1 a few hundred points make the particle 0.05 m closer
    # to the truth hundreds of times likelier and one update keeps a handful of particles. With every point scored
    # (ground included) 0.01 kept a median ESS of 20 % on tests/test_ndt3d_localizer.py's drive. With the ground left
    # out (score_ground_clearance) every scored point is structure, and where structure is sparse fewer than
    # scan_points are left, so the same temperature pulls less. Re-derived on the 3D matrix (tests/test_3d_matrix.py,
    # filter seed 0): 0.005 keeps a median ESS of 55-62 % but lets yaw reach 0.032 rad in 1 rad/s turns; 0.01 leaves
    # 0.103 m mean error on the sparse platform and 0.036 rad of yaw starting in motion; 0.02 keeps all nine worlds
    # within 0.044-0.061 m mean, 0.144 m max, 0.023 rad yaw, with a median ESS of 2-5 % (resampled every update).
    likelihood_temperature: float = P.param(
        0.02,
        doc="Exponent on the scan's NDT likelihood (log w += t * score); below 1 it undoes part of the "
        "independence assumption between points. Scales with scan_points: halve it when doubling them",
        group="ndt",
        low=0.0001,
        high=1.0,
        step=0.0001,
    )
    # --- scan (prism_loc.cloud)
    scan_points: int = P.param(
        600,
        doc="Points of the deskewed, downsampled cloud scored per particle, drawn at random",
        group="scan",
        low=10,
        high=100_000,
        step=10,
    )
    scan_leaf_size: float = _length(
        0.3, "Voxel downsampling leaf of the cloud before the draw", "scan", 0.01, 5.0, 0.01
    )
    scan_min_range: float = _length(
        0.5, "Points closer to the sensor are dropped (robot body)", "scan", 0.0, 100.0, 0.1
    )
    scan_max_range: float = _length(60.0, "Points farther from the sensor are dropped", "scan", 0.1, 1000.0, 0.5)
    scan_min_height: float = _length(
        -100.0, "Points below this z in the base frame are dropped (-100: no crop)", "scan", -100.0, 100.0, 0.05
    )
    scan_max_height: float = _length(
        100.0, "Points above this z in the base frame are dropped (100: no crop)", "scan", -100.0, 100.0, 0.05
    )
    # Ground points constrain z, roll and pitch, which the ground grid gives every particle already; in x, y and yaw
    # they score alike wherever a particle stands, so a scan that is mostly ground (an open platform: 55-65 % of the
    # downsampled points) dilutes the tempered score of the few walls and poles that tell particles apart. 0.3 m:
    # above the ground grid's fit (5 cm inliers) plus the lidar's range noise and the tilt of a 0.3 m voxel 20 m
    # out, below a kerb or a crate. Issue 17: on its platform world ndt3d's mean / max error went from 0.149 /
    # 0.514 m with every point scored to 0.034 / 0.102 m with scan_min_height 0.3, which this does on ramps too.
    score_ground_clearance: float = _length(
        0.3,
        "Scan points less than this above the map's ground (at the predicted pose) are left out of the NDT score: "
        "they tell z / roll / pitch, which the ground grid gives, not x / y / yaw (0: score every point)",
        "scan",
        0.0,
        5.0,
        0.05,
    )
    deskew_cloud: bool = P.param(
        True,
        doc="Move each point to the base pose at the cloud's stamp with the odometry over the sweep (per-point "
        "times needed)",
        group="scan",
    )
    # --- ground (z, roll, pitch of a particle from the map)
    ground_cell_size: float = _length(
        0.5, "Cell of the ground grid fitted to the map's lowest points (z, roll, pitch under a particle)",
        "ground", 0.1, 10.0, 0.05,
    )  # fmt: skip
    base_height: float = _length(
        0.0, "Height of the base frame's origin above the ground (0 for a base_link at the wheels' contact)",
        "ground", -5.0, 5.0, 0.01,
    )  # fmt: skip
    # --- particles (nav2_amcl/src/pf/pf.c); fewer than laser2d's 2000 / 500: a particle scores 3D points
    min_particles: int = mcl_params.min_particles(200)
    max_particles: int = mcl_params.max_particles(1000)
    pf_err: float = mcl_params.pf_err()
    pf_z: float = mcl_params.pf_z()
    # --- update
    update_min_d: float = mcl_params.update_min_d()
    update_min_a: float = mcl_params.update_min_a()
    resample_interval: int = mcl_params.resample_interval()
    # --- recovery (augmented MCL, Thrun et al. table 8.3)
    recovery_alpha_slow: float = mcl_params.recovery_alpha_slow()
    recovery_alpha_fast: float = mcl_params.recovery_alpha_fast()
    # --- frames
    # base_link, not nav2_amcl's base_footprint: the estimate is a full pose (z, roll, pitch from the ground), the
    # pose of the body frame REP-105 names base_link; REP-120's base_footprint is its projection on the floor and
    # carries no roll or pitch. 3D localizers (fusion3d, Autoware's ndt_scan_matcher, lidar_localization_ros2) use base_link.
    base_frame_id: str = mcl_params.base_frame_id("base_link")
    odom_frame_id: str = mcl_params.odom_frame_id()
    global_frame_id: str = mcl_params.global_frame_id()
    transform_tolerance: float = mcl_params.transform_tolerance("a cloud")
    # --- initial pose
    set_initial_pose: bool = mcl_params.set_initial_pose()
    initial_pose_x: float = mcl_params.initial_pose_x()
    initial_pose_y: float = mcl_params.initial_pose_y()
    initial_pose_z: float = mcl_params.initial_pose_z("Initial z in the map (unused: z comes from the ground grid)")
    initial_pose_yaw: float = mcl_params.initial_pose_yaw()
    initial_std_x: float = mcl_params.initial_std_x()
    initial_std_y: float = mcl_params.initial_std_y()
    initial_std_yaw: float = mcl_params.initial_std_yaw()

    def __post_init__(self) -> None:
        super().__post_init__()  # per-field ranges (also for direct construction), the search's height band
        mcl_params.check_particle_counts(self)
        if self.scan_max_range <= self.scan_min_range:
            raise UserError(
                f"scan_max_range ({self.scan_max_range}) must exceed scan_min_range ({self.scan_min_range})"
            )
        if self.scan_max_height <= self.scan_min_height:
            raise UserError(
                f"scan_max_height ({self.scan_max_height}) must exceed scan_min_height ({self.scan_min_height})"
            )


def load_ndt3d_params(path: str | Path) -> Ndt3dParams:
    """Our `backend: ndt3d` parameter file (`backend: ndt3d` + `params: {...}`)."""
    return P.load_yaml(Ndt3dParams, path, backend="ndt3d")

"""The laser2d tuning surface: nav2_amcl's full parameter set, one declaration each.

Names and defaults follow nav2_amcl's `AmclNode` constructor (nav2_amcl/src/amcl_node.cpp, `add_parameter`),
so a pasted nav2 params file (`amcl: ros__parameters: ...`) loads. Where nav2's name is cryptic we use a
descriptive one and keep nav2's as the alias, as beluga does (beluga/motion/differential_drive_model.hpp:
"rotation noise from rotation ... also known as alpha1").

The MCL fields every planar MCL backend shares (motion noise, particles, update gates, recovery, frames, initial
pose) are declared in `prism_loc.mcl.params`; this file places them and declares the laser, map and ROS ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.mcl import params as mcl_params
from prism_loc.relocalization.params import RelocalizationParams

# ROS plumbing that a nav2 params file carries for the node, not for the filter: accepted and dropped.
NAV2_IGNORED_KEYS = frozenset(
    {
        "use_sim_time",
        "bond_heartbeat_period",
        "bond_disable_heartbeat_timeout",
        "introspection_mode",
        "service_introspection_mode",
        "allow_parameter_qos_overrides",
        "autostart",
    }
)

LASER_MODELS = ("likelihood_field", "beam", "likelihood_field_prob")

# Parameters the sensor model is built from: changing one rebuilds it (see Laser2dLocalizer.set_params).
SENSOR_FIELDS = (
    "laser_model_type",
    "laser_likelihood_max_dist",
    "field_from_surfaces",
    "sigma_hit",
    "z_hit",
    "z_rand",
    "z_short",
    "z_max",
    "lambda_short",
    "importance_factor",
    "do_beamskip",
    "beam_skip_distance",
    "beam_skip_threshold",
    "beam_skip_error_threshold",
)


# Motion noise: all five alphas are nav2's 0.2, each for its own reason. alpha2 .. alpha4 (issue 11 had 0.05): 0.05
# was chosen on the accuracy matrix with nav2's update gate, where one update carried 0.25 m of driving and 0.2
# spread it by 11 cm; with an update at every scan (3 cm at
# 0.25 m/s) 0.2 spreads each by 1.4 cm and the matrix holds either way (corridor 0.0052 / 0.0274 m at 0.05,
# 0.0050 / 0.0214 m at 0.2). On the real logs 0.05 is too sure of the odometry: on the TurtleBot 4 take 1 the cloud
# (1.7 cm std) sat 6 cm beside the scan's best fit for 11-18 s on 2 of 10 filter seeds (median wall share 0.78-0.80;
# 0.84-0.89 on the others); at 0.2 the worst seed is 0.83, take 2's p10 0.88-0.91 -> 0.92 on 4 seeds, the Intel Lab
# 0.128 / 0.847 -> 0.126 / 0.799 m, the Neatos within 2 mm (docs/accuracy.md "laser2d on real logs").
# alpha1 (rotation noise from rotation), not 0.05: real robots slip on in-place turns (the Olin
# TurtleBot 4 drive loses the scan's fit at each one, 12-13 s, 17-21 s, 24.9 s, 28 s, 41-46 s) by 10-20 % of the
# angle. With an update at every scan a turn of angle R is split into n ~ 8 updates and the cloud's rotation spread
# over it is sqrt(alpha1) R / sqrt(n): 8 % of the turn at 0.05, 16 % at 0.2. On that drive p10 0.871 -> 0.884
# (README "laser2d on real logs"); the accuracy matrix holds.
_ALPHA = mcl_params.NAV2_ALPHA
# Updates are cheap now (a few ms at 240 beams with numba), so laser2d updates at every scan that moved (0: any
# motion; a robot standing still still gets no update). Between gated updates the pose at a scan is the last
# map -> odom plus the odometry, which is what slips: on the TurtleBot 4 drive the p10 of the wall share at every
# scan goes 0.782 -> 0.871 with nav2's gate removed (README "laser2d on real logs"). The cost: about 6x the updates
# (258 instead of 43 on that 46 s drive; 7.8 s of CPU for the replay instead of 3.6 s).
UPDATE_EVERY_SCAN = 0.0


@dataclass(frozen=True)
class Laser2dParams(RelocalizationParams):
    """Likelihood-field KLD-MCL, nav2_amcl's parameters with nav2's defaults except where `nav2_default` says.

    The global-relocalization fields (`bbs_*`) come from the base class, so one file tunes both.
    """

    # --- motion (nav2_amcl/src/motion_model/*.cpp)
    rot_noise_from_rot: float = mcl_params.alpha("alpha1", _ALPHA, against_nav2=True)
    rot_noise_from_trans: float = mcl_params.alpha("alpha2", _ALPHA, against_nav2=True)
    trans_noise_from_trans: float = mcl_params.alpha("alpha3", _ALPHA, against_nav2=True)
    trans_noise_from_rot: float = mcl_params.alpha("alpha4", _ALPHA, against_nav2=True)
    # nav2's: the matrix has no omnidirectional robot to choose another on
    strafe_noise_from_trans: float = mcl_params.alpha("alpha5", _ALPHA, against_nav2=True)
    robot_model_type: str = mcl_params.robot_model_type()
    # --- sensor (nav2_amcl/src/sensors/laser/*.cpp)
    # Our one default that is not nav2's (nav2: likelihood_field). nav2's sum of cubes, p = 1 + sum pz^3, spans at
    # most 1 .. 1 + max_beams * 0.16: with nav2's alphas (0.2) the cloud spreads faster than it sharpens, and on the
    # seeded simulated drives the mean error stays near 0.06 m (tests/test_laser2d_accuracy.py asks <= 0.05 m); the
    # product of beam likelihoods (Thrun et al. table 6.3) gives 0.016 m there, and 88-100 % of the Olin TurtleBot 4
    # scan endpoints within 0.1 m of a wall against 67-97 %. A nav2 params file names its model and gets it.
    laser_model_type: str = P.param(
        "likelihood_field_prob",
        doc="Laser model: likelihood_field_prob (sum of log pz, beam skipping), likelihood_field (nav2's default, "
        "its sum of cubes: 0.07 m mean error on the sample drive against 0.02 m) or beam (ray casting)",
        group="sensor",
        nav2="laser_model_type",
        choices=LASER_MODELS,
        nav2_default="likelihood_field",
    )
    laser_likelihood_max_dist: float = P.param(
        2.0,
        doc="Distance to an obstacle at which the likelihood field saturates (map inflation distance)",
        group="sensor",
        unit="m",
        low=0.05,
        high=20.0,
        step=0.05,
        nav2="laser_likelihood_max_dist",
    )
    laser_max_range: float = P.param(
        100.0,
        doc="Maximum range used; -1 uses the scan's range_max",
        group="sensor",
        unit="m",
        low=-1.0,
        high=1000.0,
        step=0.5,
        nav2="laser_max_range",
    )
    laser_min_range: float = P.param(
        -1.0,
        doc="Minimum range used; -1 uses the scan's range_min",
        group="sensor",
        unit="m",
        low=-1.0,
        high=100.0,
        step=0.05,
        nav2="laser_min_range",
    )
    deskew_scan: bool = P.param(
        True,
        doc="Move each beam to the pose at the scan's stamp with the odometry velocity (nav2 does not: off = nav2)",
        group="sensor",
    )
    # nav2 measures the likelihood field to any occupied cell, so an endpoint inside a wall thicker than a cell scores
    # as well as one on its face, and the field is one-sided at every thick wall: where the scan sees one end wall (a
    # long corridor) the cloud's spread along it is pulled into that wall. Measured to the faces (likelihood_field.py),
    # the corridor of the accuracy matrix goes from 0.040 / 0.087 m to 0.013 / 0.044 m (mean / max after 10 s, 3
    # seeds), every other world and the sample improve, and the Olin TurtleBot 4 scans fit as well (median 0.967).
    field_from_surfaces: bool = P.param(
        True,
        doc="Likelihood field measured to the occupied cells facing free space, so an endpoint inside a thick wall is "
        "penalised (nav2 measures to any occupied cell: off = nav2)",
        group="sensor",
    )
    # Not nav2's 60: at 6 deg apart, beams miss the few features a long corridor has (a door 5 m away along a side
    # wall spans about 2 deg), and the along-corridor error grows with the distance from the last one. 240 (1.5 deg)
    # improves every world of the accuracy matrix and the sample (0.019 / 0.045 -> 0.011 / 0.033 m after 10 s, with
    # sigma_hit 0.1 and the alphas at 0.05); the fused numba kernel keeps an update of 2000 x 240 within a few ms.
    max_beams: int = P.param(
        240,
        doc="Beams per scan used in an update, taken evenly from the valid returns (nav2: 60)",
        group="sensor",
        low=2,
        high=10000,
        step=1,
        nav2="max_beams",
        nav2_default=60,
    )
    # Not nav2's 0.2: the map is drawn at 0.05 m and a lidar's range noise is 0.01-0.03 m, so 0.2 m blurs away the
    # shape of door jambs and furniture; 0.1 m sharpens the fit on every world of the matrix (alone: the sample
    # 0.019 -> 0.016 m mean; with the other two departures see max_beams).
    sigma_hit: float = P.param(
        0.1,
        doc="Std of the Gaussian hit model (nav2: 0.2)",
        group="sensor",
        unit="m",
        low=0.005,
        high=5.0,
        step=0.005,
        nav2="sigma_hit",
        nav2_default=0.2,
    )
    z_hit: float = P.param(
        0.5, doc="Mixture weight of the hit part", group="sensor", low=0.0, high=1.0, step=0.01, nav2="z_hit"
    )
    z_rand: float = P.param(
        0.5,
        doc="Mixture weight of the random-measurement part",
        group="sensor",
        low=0.0,
        high=1.0,
        step=0.01,
        nav2="z_rand",
    )
    z_short: float = P.param(
        0.05,
        doc="Beam model: mixture weight of short readings",
        group="sensor",
        low=0.0,
        high=1.0,
        step=0.01,
        nav2="z_short",
    )
    z_max: float = P.param(
        0.05,
        doc="Beam model: mixture weight of max-range readings",
        group="sensor",
        low=0.0,
        high=1.0,
        step=0.01,
        nav2="z_max",
    )
    lambda_short: float = P.param(
        0.1,
        doc="Beam model: exponential decay rate of the short-reading part",
        group="sensor",
        unit="1/m",
        low=0.001,
        high=10.0,
        step=0.01,
        nav2="lambda_short",
    )
    # Not nav2's value (nav2 hard-codes 1 in amcl_node.cpp). With 1, sixty beams treated as independent make one
    # update collapse the cloud: on the seeded simulated drive the first update keeps an ESS of 0.9 % of the
    # particles (tests/test_laser2d_accuracy.py wants > 5 %); 0.2 kept 8 % with the same accuracy. 0.05, not 0.2
    # (issue 18): with an update at every scan the same walls are scored over and over, and 240 beams at 0.2 weigh
    # like 48 independent ones; on the Intel Lab's in-place spins (7.4 rad at 713-730 s, the odometry within 2 % of
    # the reference's turn) that cloud walked 0.55 m off while nav2 stayed within 0.22 m. At 0.05 the error at the
    # 909 reference scans goes 0.089 / 0.606 -> 0.076 / 0.267 m (mean / max) and the p10 wall share at every scan
    # 0.627 -> 0.733; the Neatos within 6 mm, the TurtleBot 4 p10s the same (take 1's median 0.864 -> 0.840, inside
    # its seed spread), the matrix's worlds worse (corridor mean 0.005 -> 0.010 m) but within their bounds
    # (docs/accuracy.md "laser2d on real logs": the real logs win).
    importance_factor: float = P.param(
        0.05,
        doc="likelihood_field_prob: exponent on each beam's likelihood (Thrun et al. sec. 6.3.4); below 1 it undoes "
        "part of the independence assumption between neighbouring beams (nav2 fixes it at 1)",
        group="sensor",
        low=0.01,
        high=1.0,
        step=0.01,
    )
    do_beamskip: bool = P.param(
        False,
        doc="likelihood_field_prob: skip beams most particles disagree with, once the filter has converged",
        group="sensor",
        nav2="do_beamskip",
    )
    beam_skip_distance: float = P.param(
        0.5,
        doc="Beam skipping: a beam agrees with the map when its endpoint is closer than this to an obstacle",
        group="sensor",
        unit="m",
        low=0.0,
        high=10.0,
        step=0.05,
        nav2="beam_skip_distance",
    )
    beam_skip_threshold: float = P.param(
        0.3,
        doc="Beam skipping: a beam is kept when more than this fraction of particles agree with it",
        group="sensor",
        low=0.0,
        high=1.0,
        step=0.01,
        nav2="beam_skip_threshold",
    )
    beam_skip_error_threshold: float = P.param(
        0.9,
        doc="Beam skipping: when this fraction of beams or more would be skipped, integrate all of them",
        group="sensor",
        low=0.0,
        high=1.0,
        step=0.01,
        nav2="beam_skip_error_threshold",
    )
    # --- particles (nav2_amcl/src/pf/pf.c)
    min_particles: int = mcl_params.min_particles(500)
    max_particles: int = mcl_params.max_particles(2000)
    pf_err: float = mcl_params.pf_err()
    pf_z: float = mcl_params.pf_z()
    # --- update
    # An update at every scan that moved at all, not nav2's 0.25 m / 0.2 rad gate (UPDATE_EVERY_SCAN says why)
    update_min_d: float = mcl_params.update_min_d(UPDATE_EVERY_SCAN)
    update_min_a: float = mcl_params.update_min_a(UPDATE_EVERY_SCAN)
    resample_interval: int = mcl_params.resample_interval()
    # --- recovery (augmented MCL, Thrun et al. table 8.3)
    recovery_alpha_slow: float = mcl_params.recovery_alpha_slow()
    recovery_alpha_fast: float = mcl_params.recovery_alpha_fast()
    freespace_downsampling: bool = P.param(
        False,
        doc="Draw random particles from every other free cell in x and y only (nav2: saves memory on large maps)",
        group="recovery",
        nav2="freespace_downsampling",
    )
    # --- frames
    base_frame_id: str = mcl_params.base_frame_id("base_footprint")
    odom_frame_id: str = mcl_params.odom_frame_id()
    global_frame_id: str = mcl_params.global_frame_id()
    tf_broadcast: bool = P.param(True, doc="Publish map -> odom (for exporters)", group="frames", nav2="tf_broadcast")
    transform_tolerance: float = mcl_params.transform_tolerance("a scan")
    # --- initial pose
    set_initial_pose: bool = mcl_params.set_initial_pose()
    always_reset_initial_pose: bool = P.param(
        False,
        doc="On reset require a new initial pose instead of the last estimate",
        group="initial_pose",
        nav2="always_reset_initial_pose",
    )
    initial_pose_x: float = mcl_params.initial_pose_x()
    initial_pose_y: float = mcl_params.initial_pose_y()
    initial_pose_z: float = mcl_params.initial_pose_z("Initial z (unused in 2D)")
    initial_pose_yaw: float = mcl_params.initial_pose_yaw()
    # nav2's RViz spread (see prism_loc.mcl.params); nav2 has no parameter for it.
    initial_std_x: float = mcl_params.initial_std_x()
    initial_std_y: float = mcl_params.initial_std_y()
    initial_std_yaw: float = mcl_params.initial_std_yaw()
    # --- ros (used by the session and the exporters, not by the filter)
    scan_topic: str = P.param("scan", doc="Laser scan topic", group="ros", nav2="scan_topic")
    map_topic: str = P.param("map", doc="Map topic", group="ros", nav2="map_topic")
    first_map_only: bool = P.param(False, doc="Ignore map messages after the first", group="ros", nav2="first_map_only")
    save_pose_rate: float = P.param(
        0.5,
        doc="Rate at which nav2 stores the last pose as initial_pose (-1 disables)",
        group="ros",
        unit="Hz",
        low=-1.0,
        high=100.0,
        step=0.1,
        nav2="save_pose_rate",
    )

    def __post_init__(self) -> None:
        base_check = getattr(super(), "__post_init__", None)
        if base_check is not None:
            base_check()
        check_laser2d_params(self)


def check_laser2d_params(params: Laser2dParams) -> None:
    """Cross-field rules the per-field ranges cannot express; a subclass calls this from its __post_init__."""
    mcl_params.check_particle_counts(params)
    if params.z_hit + params.z_rand <= 0.0:
        raise UserError("z_hit + z_rand must be positive: with both zero every beam has likelihood 0")
    if params.laser_model_type == "beam" and params.z_hit + params.z_short + params.z_max + params.z_rand <= 0.0:
        raise UserError("z_hit + z_short + z_max + z_rand must be positive for laser_model_type beam")
    if 0.0 < params.laser_max_range <= params.laser_min_range:
        raise UserError(
            f"laser_max_range ({params.laser_max_range}) must exceed laser_min_range ({params.laser_min_range})"
        )


def load_laser2d_params(path: str | Path) -> Laser2dParams:
    """Our `backend: laser2d` parameter file or a nav2 params file (`amcl: ros__parameters:`)."""
    try:
        return P.load_yaml(Laser2dParams, path, backend="laser2d", ignored=NAV2_IGNORED_KEYS, nav2_node="amcl")
    except UserError as exc:
        # Cross-field errors come from __post_init__, which does not know the file: name it here.
        if str(path) in str(exc):
            raise
        raise UserError(f"{path}: {exc}") from None

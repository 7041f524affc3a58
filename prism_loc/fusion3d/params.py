"""The fusion3d tuning surface: IMU noise, GNSS, gating, initialisation, mounts and frames, one declaration each.

IMU noise follows the continuous-time convention of Kalibr's imu.yaml (`accelerometer_noise_density`,
`gyroscope_noise_density`, `accelerometer_random_walk`, `gyroscope_random_walk`, named in each doc): a datasheet /
Allan-variance number pastes in unchanged (not as `nav2=` aliases: nav2 has no such node). The filter integrates
them over each IMU interval (Solà 2017 eq. 271, see eskf.process_noise). `gyro_turn_std` and `accel_turn_std` are not
Kalibr's: attitude and velocity noise per square root of the angle turned, for IMU errors that come with rotation.
NDT registration settings are `ndt_*` (the Newton settings themselves keep prism_loc.ndt.registration's PCL
defaults); the gate's lock-out guard `gate_lockout_*`; the corrections' watchdog `correction_timeout`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.fusion3d.eskf import STANDARD_GRAVITY
from prism_loc.global3d.params import Relocalization3dParams

PI = math.pi


def _f(default: float, doc: str, group: str, unit: str, low: float, high: float, step: float) -> float:
    return P.param(default, doc=doc, group=group, unit=unit, low=low, high=high, step=step)


def _frame(default: str, doc: str) -> str:
    return P.param(default, doc=doc, group="frames")


@dataclass(frozen=True)
class Fusion3dParams(Relocalization3dParams):
    """ESKF fusion of IMU, GNSS and NDT registration against a .pcd map (without a map: IMU + GNSS).

    The global-localization fields (`bbs_*`, `reloc3d_*`, `global_localization_at_start`) come from the base class.
    """

    # --- imu noise (Solà 2017 eqs. 270-271)
    accel_noise_density: float = _f(
        0.02, "Accelerometer white noise density; also known as accelerometer_noise_density (Kalibr)",
        "imu noise", "m/s^2/sqrt(Hz)", 0.0, 1.0, 0.0001,
    )  # fmt: skip
    gyro_noise_density: float = _f(
        0.002, "Gyroscope white noise density; also known as gyroscope_noise_density (Kalibr)",
        "imu noise", "rad/s/sqrt(Hz)", 0.0, 0.1, 0.00001,
    )  # fmt: skip
    accel_bias_random_walk: float = _f(
        0.0005, "Accelerometer bias random walk; also known as accelerometer_random_walk (Kalibr)",
        "imu noise", "m/s^3/sqrt(Hz)", 0.0, 0.1, 0.00001,
    )  # fmt: skip
    gyro_bias_random_walk: float = _f(
        0.00005, "Gyroscope bias random walk; also known as gyroscope_random_walk (Kalibr)",
        "imu noise", "rad/s^2/sqrt(Hz)", 0.0, 0.01, 0.000001,
    )  # fmt: skip
    gyro_turn_std: float = _f(
        0.0, "Attitude noise per square root of the angle turned about each gyro axis: an angle random walk in "
        "rotation, not time, for scale-factor and misalignment errors that a turn brings (0: none)",
        "imu noise", "rad/sqrt(rad)", 0.0, 1.0, 0.001,
    )  # fmt: skip
    accel_turn_std: float = _f(
        0.0, "Velocity noise per square root of the angle turned: the accelerometer's counterpart of gyro_turn_std "
        "(0: none)", "imu noise", "m/s/sqrt(rad)", 0.0, 10.0, 0.001,
    )  # fmt: skip
    gravity: float = _f(
        STANDARD_GRAVITY, "Magnitude of gravity, along -z of the world (ENU)", "imu noise", "m/s^2", 9.7, 9.9, 0.00001
    )
    imu_max_dt: float = _f(
        0.1, "Longest gap between IMU samples that is integrated; a longer one restarts the clock without motion",
        "imu noise", "s", 0.001, 1.0, 0.001,
    )  # fmt: skip

    # --- initial uncertainty (the first P)
    initial_position_std: float = _f(
        1.0, "Standard deviation of the first position when given as an initial pose", "initial state", "m",
        0.0, 100.0, 0.01,
    )  # fmt: skip
    initial_velocity_std: float = _f(
        0.5, "Standard deviation of the first velocity", "initial state", "m/s", 0.0, 20.0, 0.01
    )
    initial_roll_pitch_std: float = _f(
        0.02, "Standard deviation of the first roll and pitch (from gravity)", "initial state", "rad", 0.0, 1.0, 0.001
    )
    initial_yaw_std: float = _f(0.2, "Standard deviation of the first yaw", "initial state", "rad", 0.0, PI, 0.001)
    initial_accel_bias_std: float = _f(
        0.1, "Standard deviation of the first accelerometer bias (zero)", "initial state", "m/s^2", 0.0, 5.0, 0.001
    )
    initial_gyro_bias_std: float = _f(
        0.005, "Standard deviation of the first gyro bias (the still window's mean rate)", "initial state", "rad/s",
        0.0, 0.5, 0.0001,
    )  # fmt: skip

    # --- gating
    gate_probability: float = _f(
        0.999, "Chi-square gate: a measurement whose Mahalanobis distance lies beyond this quantile for its degrees "
        "of freedom is not fused (and counted); 1 disables the gate", "gating", "", 0.5, 1.0, 0.0001,
    )  # fmt: skip

    # --- gating lock-out guard
    gate_lockout_rejections: int = P.param(
        10, doc="After this many consecutive gate rejections of one source (GNSS or NDT), its next measurement is "
        "fused ungated, the position (and for NDT attitude) uncertainty first widened to cover its residual, so a "
        "filter that drifted cannot refuse every fix forever", group="gating", unit="rejections", low=1, high=1000,
        step=1,
    )  # fmt: skip

    # --- ndt registration (prism_loc.ndt.registration, Magnusson 2009 ch. 6)
    ndt_resolution: float = _f(
        1.0, "Voxel edge of the NDT map built from the .pcd (PCL's resolution)", "ndt", "m", 0.1, 10.0, 0.05
    )
    ndt_scan_leaf_size: float = _f(
        0.5, "Voxel edge of the scan's downsampling before registration (first point per voxel)", "ndt", "m",
        0.05, 5.0, 0.05,
    )  # fmt: skip
    ndt_scan_points: int = P.param(
        2000, doc="At most this many scan points registered (a seeded draw after the downsampling)", group="ndt",
        unit="points", low=50, high=100000, step=50,
    )  # fmt: skip
    ndt_min_range: float = _f(1.0, "Scan points closer to the sensor are dropped", "ndt", "m", 0.0, 100.0, 0.1)
    ndt_max_range: float = _f(60.0, "Scan points farther from the sensor are dropped", "ndt", "m", 0.5, 1000.0, 0.5)
    ndt_independent_points: float = _f(
        600.0, "The registration's Hessian covariance takes every point as independent and shrinks as 1 / N; it is "
        "scaled by N / this (larger: NDT trusted more), and the deskew's twist error, mean point time^2 x the twist's "
        "covariance (the filter's and one gyro sample's noise), is added. Why: against the 3D matrix's truth the "
        "registrations' roll / pitch errors were the deskew's (correlation 0.87-0.98 with its gyro sample's error x "
        "the mean point time; 1.0-1.4 mrad, 1.0-3.5x the variance given at 70), their translation 2-20x below; "
        "with the deskew term the Hessian part fits N / 205-560 on the nine worlds, and 600 (tests/test_3d_matrix.py, "
        "docs/backends.md) is the largest value tried with no world's NIS or NEES above its 95 % band; four worlds' "
        "are below (the scenes' spread), against six at 70 without the term",
        "ndt", "points", 1.0, 100000.0, 1.0,
    )  # fmt: skip
    ndt_min_score: float = _f(
        0.3, "A registration whose score per point, over the best a point can score (-d1, Magnusson 2009 eq. 6.8), "
        "is below this is not fused (counted in ndt_low_score)", "ndt", "per point", 0.0, 10.0, 0.01,
    )  # fmt: skip
    ndt_max_iterations: int = P.param(
        35, doc="Newton iterations at most per registration (PCL's maximum_iterations); a registration that did "
        "not converge within them is not fused", group="ndt", unit="iterations", low=1, high=1000, step=1,
    )  # fmt: skip
    ndt_transformation_epsilon: float = _f(
        0.001, "A registration has converged when a Newton step is shorter than this, a norm over m and rad (PCL's "
        "transformation_epsilon, whose 0.01 stopped a start 0.07 rad off 0.04 rad short on simulate3d: a biased "
        "first fix the gate then defended)", "ndt", "m | rad", 1e-6, 0.1, 1e-4,
    )  # fmt: skip
    ndt_neighbours: int = P.param(
        7, doc="Map voxels each scan point is scored against: 7 = its own and the 6 face neighbours (ndt_omp DIRECT7), "
        "27 = those whose mean is within one resolution (PCL's radius search, ~1.6x slower), 1 = its own (DIRECT1)",
        group="ndt", unit="voxels", low=1, high=27, step=1,
    )  # fmt: skip
    ndt_deskew: bool = P.param(
        True, doc="Deskew each sweep with the IMU-propagated motion (per-point times) before registering it",
        group="ndt",
    )  # fmt: skip

    # --- gnss
    gnss_min_status: int = P.param(
        0, doc="Lowest NavSatStatus fused: -1 no fix, 0 fix, 1 SBAS, 2 GBAS (RTK) as sensor_msgs/NavSatStatus",
        group="gnss", low=-1, high=2, step=1,
    )  # fmt: skip
    gnss_fallback_horizontal_std: float = _f(
        2.0, "East / north standard deviation of fixes whose position_covariance_type is 0 (unknown)", "gnss", "m",
        0.001, 100.0, 0.001,
    )  # fmt: skip
    gnss_fallback_vertical_std: float = _f(
        4.0, "Up standard deviation of fixes whose position_covariance_type is 0 (unknown)", "gnss", "m",
        0.001, 100.0, 0.001,
    )  # fmt: skip
    datum_latitude: float = _f(0.0, "WGS84 latitude of the map origin (ENU datum)", "gnss", "deg", -90.0, 90.0, 1e-7)
    datum_longitude: float = _f(
        0.0, "WGS84 longitude of the map origin (ENU datum)", "gnss", "deg", -180.0, 180.0, 1e-7
    )
    datum_altitude: float = _f(
        0.0, "Ellipsoidal (WGS84) altitude of the map origin", "gnss", "m", -1000.0, 10000.0, 0.001
    )
    datum_from_first_fix: bool = P.param(
        False, doc="Take the first valid fix as the datum (no map alignment: for GNSS + IMU runs without a map); "
        "without a map and with datum_latitude and datum_longitude both 0 (unset) the first fix is the datum anyway",
        group="gnss",
    )  # fmt: skip
    gnss_max_datum_distance: float = _f(
        10000.0, "A fix farther than this from the datum is refused with an ERROR naming the datum: a robot's map "
        "is a site, not a continent (10 km: at that distance the ENU plane's up is 1.6 mrad off the local vertical, "
        "10 km / 6371 km, a tenth of initial_roll_pitch_std; a fix 4,000 km off means a wrong or missing datum)",
        "gnss", "m", 100.0, 1000000.0, 100.0,
    )  # fmt: skip
    gnss_antenna_x: float = _f(0.0, "Antenna x in base_link when the log has no TF for it", "gnss", "m", -10, 10, 0.001)
    gnss_antenna_y: float = _f(0.0, "Antenna y in base_link when the log has no TF for it", "gnss", "m", -10, 10, 0.001)
    gnss_antenna_z: float = _f(0.0, "Antenna z in base_link when the log has no TF for it", "gnss", "m", -10, 10, 0.001)

    # --- imu mount (base_link <- imu), used when the log has no TF for the IMU's frame
    imu_mount_roll: float = _f(
        0.0, "IMU mount roll in base_link (no TF for the IMU)", "imu mount", "rad", -PI, PI, 0.001
    )
    imu_mount_pitch: float = _f(
        0.0, "IMU mount pitch in base_link (no TF for the IMU)", "imu mount", "rad", -PI, PI, 0.001
    )
    imu_mount_yaw: float = _f(0.0, "IMU mount yaw in base_link (no TF for the IMU)", "imu mount", "rad", -PI, PI, 0.001)
    imu_mount_x: float = _f(0.0, "IMU x in base_link (no TF for the IMU)", "imu mount", "m", -10.0, 10.0, 0.001)
    imu_mount_y: float = _f(0.0, "IMU y in base_link (no TF for the IMU)", "imu mount", "m", -10.0, 10.0, 0.001)
    imu_mount_z: float = _f(0.0, "IMU z in base_link (no TF for the IMU)", "imu mount", "m", -10.0, 10.0, 0.001)

    # --- initialisation (initialization.py)
    still_window: float = _f(
        1.0, "Duration of IMU samples that must be still for roll, pitch and gyro bias", "initialization", "s",
        0.1, 10.0, 0.1,
    )  # fmt: skip
    still_accel_std_max: float = _f(
        0.05, "Still when every accelerometer axis' standard deviation over the window is below this",
        "initialization", "m/s^2", 0.001, 2.0, 0.001,
    )  # fmt: skip
    still_gyro_std_max: float = _f(
        0.01, "Still when every gyro axis' standard deviation over the window is below this",
        "initialization", "rad/s", 0.0001, 0.5, 0.0001,
    )  # fmt: skip
    yaw_track_min_distance: float = _f(
        5.0, "Without an initial pose, yaw is the heading of the GNSS track once the antenna moved this far",
        "initialization", "m", 0.5, 100.0, 0.1,
    )  # fmt: skip
    yaw_track_max_turn: float = _f(
        0.1, "The GNSS track chord restarts when the gyro says the body turned more than this along it",
        "initialization", "rad", 0.001, 1.0, 0.001,
    )  # fmt: skip

    yaw_sweep_count: int = P.param(
        16, doc="Without an initial pose and with a map, yaw from NDT registrations at this many yaws evenly "
        "spread over the circle at the first fix's position (best score wins); 0: no sweep", group="initialization",
        unit="yaws", low=0, high=360, step=1,
    )  # fmt: skip
    use_initial_pose: bool = P.param(
        True, doc="Take yaw from /initialpose (or a pose set in the studio); off: auto-initialisation only (NDT "
        "yaw sweep, else the GNSS track)", group="initialization",
    )  # fmt: skip

    # --- frames and output
    map_to_base_fallback: bool = P.param(
        True, doc="When the log has no odom -> base_link TF, report map -> base_link directly (map -> odom = identity)",
        group="frames",
    )  # fmt: skip
    refusal_window: float = _f(
        5.0, "WARN while a source had more than half of its corrections of the last this many seconds refused (by "
        "the gate, or an NDT registration that failed): a filter refusing most of its measurements is inconsistent "
        "(its covariance too small for its errors) and must not report tracking. 5 s: 25 RTK fixes at 5 Hz, so a 1 s "
        "jump (5 of 25 refused) does not warn, a filter refusing 73 % of its fixes does", "frames", "s", 0.5, 600.0, 0.5,
    )  # fmt: skip
    correction_timeout: float = _f(
        2.0, "WARN when neither GNSS nor NDT corrected the filter for this long (the covariance grows)",
        "frames", "s", 0.1, 600.0, 0.1,
    )  # fmt: skip
    global_localization_lost_time: float = _f(
        3.0, "With global_localization_at_start (and a map): search the whole map again when neither NDT nor GNSS "
        "corrected the running filter for this long (every registration refused, no fix); RTK fixes keep it from "
        "running", "relocalization", "s", 0.5, 600.0, 0.5,
    )  # fmt: skip
    map_frame_id: str = _frame("map", "World frame of the estimate (ENU around the datum)")
    odom_frame_id: str = _frame("odom", "Odometry frame (REP-105)")
    base_frame_id: str = _frame("base_link", "The robot's body frame, whose pose is estimated")
    imu_frame_id: str = _frame("", "The IMU's frame; empty: the Imu message's frame_id")
    gnss_frame_id: str = _frame("", "The GNSS antenna's frame; empty: the NavSatFix message's frame_id")

    def __post_init__(self) -> None:
        super().__post_init__()  # per-field ranges (also for direct construction), the search's height band
        if self.ndt_neighbours not in (1, 7, 27):
            raise UserError(f"Fusion3dParams: ndt_neighbours {self.ndt_neighbours}: expected 1, 7 or 27")
        if self.ndt_max_range <= self.ndt_min_range:
            raise UserError(
                f"Fusion3dParams: ndt_max_range ({self.ndt_max_range}) must exceed ndt_min_range ({self.ndt_min_range})"
            )

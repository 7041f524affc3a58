"""`simulate2d`: a generated building and a drive through it, written as a user would have recorded them.

Output: a Nav2 map (map.yaml + map.pgm) and a ROS 2 MCAP (drive.mcap) with /scan, /tf_static, /tf,
/odom, /map, /initialpose, /ground_truth and /cmd_vel. The seed is split (numpy SeedSequence.spawn) into
one stream per part (layout, drive, odometry, lidar, initial pose), so changing the duration does not
change the building, and the same arguments give byte-identical files. The options for what real buildings
have (`Clutter`: unmapped boxes, people, glass; wheel slip; heavier odometry noise; another lidar) draw from
three more streams spawned after those five, so a world without them is the world it always was; the slip of
in-place turns draws from a ninth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import compose, wrap_angle
from prism_loc.io.output_folder import output_folder
from prism_loc.maps.nav2_yaml import save_map_yaml
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.sim.clutter import Clutter, Scene, build_scene, scene_ranges
from prism_loc.sim.drive import STEP_S, Drive, simulate_drive
from prism_loc.sim.layout import LAYOUTS, Building, build_layout
from prism_loc.sim.lidar import LidarModel, noisy_ranges, true_ranges
from prism_loc.sim.odometry import DriftingOdometry, OdometryNoise, TurnSlip, WheelSlip, simulate_odometry
from prism_loc.sim.recording import LogPlan, write_log

START_STAMP = 1_700_000_000.0  # s: a realistic epoch, so float32 or float precision slips show
ODOM_RATE_STEPS = 10  # /odom, /tf, /ground_truth and /cmd_vel every 10th drive step: 30 Hz
INITIAL_POSE_AFTER = 0.5  # s after the start, as if someone clicked "2D Pose Estimate" in RViz
INITIAL_POSE_OFFSET = (0.2, 0.1)  # m, rad: how far off the click is from the truth
SCAN_BATCH = 50  # scans ray cast together (36,000 rays)
MAX_DURATION = 3600.0  # s
MAX_BOXES, MAX_PEOPLE = 40, 20
MAX_ODOMETRY_NOISE_SCALE = 20.0
MAX_SLIP_PER_MINUTE = 30.0
LIDAR_RATE_HZ = (1.0, 50.0)
LIDAR_BEAMS = (16, 10000)
MAX_TURN_SLIP = 1.0  # fraction of an in-place turn
MAX_SCAN_LAG = 1.0  # s

# base_footprint -> base_link -> laser. The laser is mounted backwards (yaw = pi) and off centre, so an
# estimator that ignores /tf_static gets the scan rotated by 180 degrees.
BASE_LINK_HEIGHT = 0.1  # m
LASER_IN_BASE_LINK = (0.12, -0.03, 0.2, np.pi)  # x, y, z (m), yaw (rad)


@dataclass
class SimWorld:
    out_dir: Path
    map_yaml: Path
    log_path: Path
    grid: OccupancyGrid
    building: Building
    drive: Drive  # the true trajectory at 300 Hz, time from the start of the log
    odometry: DriftingOdometry  # odom -> base_footprint at 300 Hz
    start_stamp: float  # s, stamp of the first message
    truth_t: np.ndarray  # (N,) s, stamps of /ground_truth (30 Hz)
    truth_pose: np.ndarray  # (N, 3) map -> base_footprint at truth_t, yaw wrapped
    odom_pose: np.ndarray  # (N, 3) odom -> base_footprint at truth_t, yaw wrapped
    map_to_odom: np.ndarray  # (3,) the true map -> odom at the start (odometry starts at the identity)
    laser_mount: np.ndarray  # (3,) base_footprint -> laser, planar x, y, yaw
    laser_model: LidarModel
    scan_stamps: np.ndarray  # (K,) s, stamps of the /scan messages written
    initial_pose_stamp: float
    initial_pose: np.ndarray  # (3,) the /initialpose in map
    initial_covariance: np.ndarray  # (6, 6)
    seed: int
    duration: float
    layout: str
    scan_gap: tuple[float, float] | None
    stand_still: float
    counts: dict[str, int] = field(default_factory=dict)  # messages written per topic
    scans_removed: int = 0  # by the scan gap
    clutter: Clutter = field(default_factory=Clutter)
    scene: Scene | None = None  # what the lidar saw beyond the map (None without clutter)
    odometry_noise_scale: float = 1.0
    wheel_slip: float = 0.0  # bursts per minute
    slip_bursts: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (K, 4) start, end s, fraction, rad/s
    turn_slip: float = 0.0  # largest over-count of an in-place turn, fraction of the angle
    scan_lag: float = 0.0  # s: scan stamps this much after the first beam's time

    @property
    def distance(self) -> float:
        """m driven (true)."""
        return float(np.sum(np.hypot(*np.diff(self.drive.pose[:, :2], axis=0).T)))

    def truth_at(self, stamps: np.ndarray) -> np.ndarray:
        """(..., 3) true map -> base_footprint at absolute `stamps` (s), interpolated at 300 Hz."""
        return self.drive.at(np.asarray(stamps, dtype=float) - self.start_stamp)

    def summary(self) -> str:
        topics = ", ".join(f"{topic} {n}" for topic, n in self.counts.items())
        gap = f"; {self.scans_removed} scans removed by the gap" if self.scan_gap else ""
        extras = []
        if self.clutter.any:
            extras.append(
                f"unmapped: {len(self.scene.boxes)} boxes, {len(self.scene.walkers)} people, "
                f"{int(self.scene.glass.sum())} glass cells missing {self.clutter.glass_miss:.0%} of echoes"
            )
        if self.wheel_slip > 0.0:
            extras.append(f"wheel slip: {len(self.slip_bursts)} bursts")
        if self.odometry_noise_scale != 1.0:
            extras.append(f"odometry noise x{self.odometry_noise_scale:g}")
        if self.turn_slip > 0.0:
            extras.append(f"in-place turns over-counted by up to {self.turn_slip:.0%}")
        if self.scan_lag > 0.0:
            extras.append(f"scans stamped {self.scan_lag:g} s late")
        if self.laser_model.invalid_as_zero:
            extras.append("invalid returns written as 0.0")
        lidar = self.laser_model
        extras.append(f"lidar {1.0 / lidar.scan_time:g} Hz, {lidar.beams} beams")
        return (
            f"{self.layout} world, seed {self.seed}: map {self.grid.width} x {self.grid.height} cells at "
            f"{self.grid.resolution} m -> {self.map_yaml}\n"
            f"{self.duration:g} s drive, {self.distance:.1f} m through {' -> '.join(self.drive.visited)}"
            f"{gap} -> {self.log_path}\n"
            f"messages: {topics}\n"
            f"odometry drift: scale {self.odometry.translation_scale:+.3f}, "
            f"heading {np.rad2deg(self.odometry.heading_drift_per_m):+.2f} deg/m\n" + "; ".join(extras)
        )


def _check_real_robot(turn_slip: float, scan_lag: float) -> None:
    if not 0.0 <= turn_slip <= MAX_TURN_SLIP:
        raise UserError(f"turn_slip: expected a fraction 0 to {MAX_TURN_SLIP:g}, got {turn_slip!r}")
    if not 0.0 <= scan_lag <= MAX_SCAN_LAG:
        raise UserError(f"scan_lag: expected 0 to {MAX_SCAN_LAG:g} s, got {scan_lag!r}")


def _check_options(clutter: Clutter, odometry_noise_scale: float, wheel_slip: float, lidar: LidarModel) -> None:
    if not 0 <= clutter.boxes <= MAX_BOXES:
        raise UserError(f"boxes: expected 0 to {MAX_BOXES}, got {clutter.boxes!r}")
    if not 0 <= clutter.people <= MAX_PEOPLE:
        raise UserError(f"people: expected 0 to {MAX_PEOPLE}, got {clutter.people!r}")
    if not 0.0 <= clutter.glass_miss <= 1.0:
        raise UserError(f"glass: expected a fraction 0 to 1, got {clutter.glass_miss!r}")
    if not 0.0 <= odometry_noise_scale <= MAX_ODOMETRY_NOISE_SCALE:
        raise UserError(
            f"odometry_noise_scale: expected 0 to {MAX_ODOMETRY_NOISE_SCALE:g}, got {odometry_noise_scale!r}"
        )
    if not 0.0 <= wheel_slip <= MAX_SLIP_PER_MINUTE:
        raise UserError(f"wheel_slip: expected 0 to {MAX_SLIP_PER_MINUTE:g} bursts per minute, got {wheel_slip!r}")
    rate = 1.0 / lidar.scan_time if lidar.scan_time > 0 else float("inf")
    if not LIDAR_RATE_HZ[0] <= rate <= LIDAR_RATE_HZ[1]:
        raise UserError(f"lidar rate: expected {LIDAR_RATE_HZ[0]:g} to {LIDAR_RATE_HZ[1]:g} Hz, got {rate:g}")
    if not LIDAR_BEAMS[0] <= lidar.beams <= LIDAR_BEAMS[1]:
        raise UserError(f"lidar beams: expected {LIDAR_BEAMS[0]} to {LIDAR_BEAMS[1]}, got {lidar.beams!r}")


def _check_arguments(duration: float, layout: str, scan_gap: tuple[float, float] | None, stand_still: float) -> None:
    if not 1.0 <= duration <= MAX_DURATION:
        raise UserError(f"duration: expected 1 to {MAX_DURATION:g} s, got {duration!r}")
    if layout not in LAYOUTS:
        raise UserError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")
    if not 0.0 <= stand_still < duration:
        raise UserError(f"stand_still: expected 0 <= seconds < duration ({duration:g} s), got {stand_still!r}")
    if scan_gap is not None:
        start, length = scan_gap
        if not (0.0 <= start < duration and length > 0.0):
            raise UserError(
                f"scan_gap: expected START:LEN with 0 <= START < {duration:g} s and LEN > 0, got {scan_gap!r}"
            )


def _laser_mount() -> np.ndarray:
    x, y, _z, yaw = LASER_IN_BASE_LINK
    return np.array([x, y, yaw])  # base_footprint -> base_link is a pure lift


def simulate2d(
    out_dir: str | Path,
    seed: int = 0,
    duration: float = 60.0,
    layout: str = "rooms",
    scan_gap: tuple[float, float] | None = None,
    stand_still: float = 0.0,
    lidar: LidarModel | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    clutter: Clutter | None = None,
    odometry_noise_scale: float = 1.0,
    wheel_slip: float = 0.0,
    turn_slip: float = 0.0,
    scan_lag: float = 0.0,
) -> SimWorld:
    """Generate a world into `out_dir` (map.yaml, map.pgm, drive.mcap) and return what is known about it.

    `scan_gap` = (start, length) s after the start: no /scan in that window (odometry goes on).
    `stand_still` s at the start with no motion at all. `progress(stage, done, total)` is called as the
    ray casting and the writing advance. `clutter`: unmapped boxes, people and glass (sim/clutter.py);
    `odometry_noise_scale` multiplies every odometry error; `wheel_slip` bursts of slip per minute
    (sim/odometry.py); `lidar` another lidar (rate = 1 / scan_time, beams; `invalid_as_zero` for a driver that
    writes 0.0 for no return). `turn_slip`: each in-place turn over-counted by a fraction drawn in [turn_slip / 2,
    turn_slip]; `scan_lag` s: every scan stamped that much after its first beam (a driver that stamps on arrival).
    """
    _check_arguments(duration, layout, scan_gap, stand_still)
    lidar = lidar or LidarModel()
    clutter = clutter or Clutter()
    _check_options(clutter, odometry_noise_scale, wheel_slip, lidar)
    _check_real_robot(turn_slip, scan_lag)
    out_dir = output_folder(out_dir)
    sequence = np.random.SeedSequence(seed)
    layout_rng, drive_rng, odom_rng, lidar_rng, pose_rng = (np.random.default_rng(s) for s in sequence.spawn(5))
    scene_rng, glass_rng, slip_rng = (np.random.default_rng(s) for s in sequence.spawn(3))
    turn_rng = np.random.default_rng(sequence.spawn(1)[0])
    building = build_layout(layout, layout_rng)
    scene = build_scene(building, clutter, scene_rng) if clutter.any else None
    seen = building if scene is None else replace(building, grid=scene.grid)  # the planner avoids the boxes
    drive = simulate_drive(seen, duration, stand_still, drive_rng, extra=2 * lidar.scan_time)
    noise = OdometryNoise() if odometry_noise_scale == 1.0 else OdometryNoise().scaled(odometry_noise_scale)
    slip_bursts = WheelSlip(bursts_per_minute=wheel_slip).bursts(duration, slip_rng) if wheel_slip > 0 else None
    turns = TurnSlip((turn_slip / 2.0, turn_slip)) if turn_slip > 0.0 else None
    odometry = simulate_odometry(drive.pose, STEP_S, odom_rng, noise, slip_bursts, turns, turn_rng)

    # Scans: stamp = first beam, each beam cast from the laser pose at its own time.
    stamps_rel = np.arange(int(np.floor((duration - lidar.scan_time) / lidar.scan_time + 1e-9)) + 1) * lidar.scan_time
    keep = np.ones(len(stamps_rel), dtype=bool)
    if scan_gap is not None:
        keep = ~((stamps_rel >= scan_gap[0]) & (stamps_rel < scan_gap[0] + scan_gap[1]))
    scans_removed = int(np.count_nonzero(~keep))
    stamps_rel = stamps_rel[keep]
    mount = _laser_mount()
    ranges = np.empty((len(stamps_rel), lidar.beams), dtype=np.float32)
    for first in range(0, len(stamps_rel), SCAN_BATCH):  # batches only bound memory; all rays of a batch at once
        batch = stamps_rel[first : first + SCAN_BATCH]
        beam_times = batch[:, None] + lidar.beam_offsets()[None, :]
        laser_poses = compose(drive.at(beam_times), mount)
        if scene is None:
            exact = true_ranges(building.grid, laser_poses, lidar)
        else:
            angles = laser_poses[..., 2] + lidar.beam_angles()
            exact = scene_ranges(
                scene,
                laser_poses[..., :2].reshape(-1, 2),
                angles.reshape(-1),
                beam_times.reshape(-1),
                lidar.range_max,
                glass_rng,
            ).reshape(beam_times.shape)
        ranges[first : first + len(batch)] = noisy_ranges(exact, lidar, lidar_rng)
        if progress is not None:
            progress("ray casting", first + len(batch), len(stamps_rel))

    # Initial pose: near the truth, as a user's click in RViz would be.
    truth_then = drive.at(INITIAL_POSE_AFTER)
    direction = pose_rng.uniform(-np.pi, np.pi)
    yaw_sign = pose_rng.choice([-1.0, 1.0])
    distance, yaw_off = INITIAL_POSE_OFFSET
    initial_pose = truth_then + np.array(
        [distance * np.cos(direction), distance * np.sin(direction), yaw_sign * yaw_off]
    )
    initial_pose[2] = wrap_angle(initial_pose[2])
    covariance = np.zeros((6, 6))
    covariance[0, 0] = covariance[1, 1] = 0.25  # m^2, RViz's 2D Pose Estimate
    covariance[5, 5] = (np.pi / 12.0) ** 2  # rad^2

    index = np.arange(0, int(round(duration / STEP_S)) + 1, ODOM_RATE_STEPS)
    truth_pose = drive.pose[index].copy()
    truth_pose[:, 2] = wrap_angle(truth_pose[:, 2])
    odom_pose = odometry.pose[index].copy()
    odom_pose[:, 2] = wrap_angle(odom_pose[:, 2])
    plan = LogPlan(
        start_stamp=START_STAMP,
        grid=building.grid,
        base_link_height=BASE_LINK_HEIGHT,
        laser_in_base_link=LASER_IN_BASE_LINK,
        state_times=drive.t[index],
        truth_pose=truth_pose,
        odom_pose=odom_pose,
        odom_velocity=np.stack([odometry.v[index], odometry.w[index]], axis=-1),
        command=np.stack([drive.v[index], drive.w[index]], axis=-1),
        scan_times=stamps_rel + scan_lag,  # cast at stamps_rel, stamped late
        ranges=ranges,
        lidar=lidar,
        initial_pose_time=INITIAL_POSE_AFTER,
        initial_pose=initial_pose,
        initial_covariance=covariance,
    )
    map_yaml = save_map_yaml(building.grid, out_dir / "map.yaml")
    log_path = out_dir / "drive.mcap"
    counts = write_log(log_path, plan, progress)
    return SimWorld(
        out_dir=out_dir,
        map_yaml=Path(map_yaml),
        log_path=log_path,
        grid=building.grid,
        building=building,
        drive=drive,
        odometry=odometry,
        start_stamp=START_STAMP,
        truth_t=START_STAMP + drive.t[index],
        truth_pose=truth_pose,
        odom_pose=odom_pose,
        map_to_odom=np.array([*drive.pose[0, :2], wrap_angle(drive.pose[0, 2])]),
        laser_mount=mount,
        laser_model=lidar,
        scan_stamps=START_STAMP + stamps_rel + scan_lag,
        initial_pose_stamp=START_STAMP + INITIAL_POSE_AFTER,
        initial_pose=initial_pose,
        initial_covariance=covariance,
        seed=seed,
        duration=float(duration),
        layout=layout,
        scan_gap=None if scan_gap is None else (float(scan_gap[0]), float(scan_gap[1])),
        stand_still=float(stand_still),
        counts=counts,
        scans_removed=scans_removed,
        clutter=clutter,
        scene=scene,
        odometry_noise_scale=float(odometry_noise_scale),
        wheel_slip=float(wheel_slip),
        slip_bursts=np.zeros((0, 4)) if slip_bursts is None else slip_bursts,
        turn_slip=float(turn_slip),
        scan_lag=float(scan_lag),
    )

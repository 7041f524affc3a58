"""`simulate3d`: a mesh world and a drive through it, written as a user would have recorded them.

Output in `out_dir`: map.pcd (points sampled from the mesh surfaces, noisy, voxel-downsampled, as a survey
map), drive.mcap (/points, /imu, /gnss, /odom, /tf, /tf_static, /ground_truth, /initialpose) and
world.yaml (datum, extent, seed, the objects, the sensors and their true biases). The seed is split
(numpy SeedSequence.spawn) into one stream per part, so changing the duration does not change the world
or the map, and the same arguments give byte-identical files (Embree's ray casts are deterministic; the
lidar noise is drawn for every ray, hit or not).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from prism_loc.errors import UserError
from prism_loc.io.output_folder import output_folder
from prism_loc.maps.pcd import write_pcd
from prism_loc.sim3d.lidar import SpinningLidar, raycasting_scene, sweep
from prism_loc.sim3d.path import LOOP_LENGTH, DrivePlan, loop_polyline
from prism_loc.sim3d.recording import LogPlan3d, Mount, write_log
from prism_loc.sim3d.scenario import Scenario3d
from prism_loc.sim3d.sensors import (
    GnssFixes,
    GnssModel,
    ImuModel,
    ImuSamples,
    frame_pose,
    simulate_gnss,
    simulate_imu,
    wheel_odometry,
)
from prism_loc.sim3d.survey import survey_map
from prism_loc.sim3d.world import World, build_world

START_STAMP = 1_700_000_000.0  # s
DATUM = (48.262_9, 11.668_1, 480.0)  # latitude, longitude (deg), ellipsoidal height (m) of the map origin
STATE_RATE_HZ = 50.0  # /odom, /tf, /ground_truth
ODOM_STEP = 1.0 / 200.0  # s, the wheel odometry's integration step
INITIAL_POSE_AFTER = 0.5  # s after the start
INITIAL_POSE_OFFSET = (0.2, 0.1)  # m, rad: how far off the seed is from the truth
MAX_DURATION = 600.0  # s
GNSS_JUMP_LENGTH = 1.0  # s

LIDAR_MOUNT = Mount("lidar", np.array([0.1, 0.0, 1.0]), Rotation.from_euler("xyz", [0.0, 0.01, 0.03]).as_matrix())
GNSS_MOUNT = Mount("gnss", np.array([-0.2, 0.0, 1.3]), np.eye(3))


@dataclass
class SimWorld3d:
    out_dir: Path
    map_path: Path
    log_path: Path
    world_yaml: Path
    world: World
    plan: DrivePlan
    lidar: SpinningLidar
    imu_model: ImuModel
    gnss_model: GnssModel
    mounts: dict[str, Mount]
    imu: ImuSamples
    gnss: GnssFixes
    start_stamp: float
    scan_stamps: np.ndarray  # (K,) s, absolute
    truth_t: np.ndarray  # (N,) s, absolute stamps of /ground_truth
    truth_position: np.ndarray  # (N, 3)
    truth_quaternion: np.ndarray  # (N, 4)
    map_points: int
    seed: int
    duration: float
    datum: tuple[float, float, float]
    gnss_outage: tuple[float, float] | None
    gnss_jump: tuple[float, float] | None
    counts: dict[str, int] = field(default_factory=dict)
    scenario: Scenario3d = field(default_factory=Scenario3d)

    def pose_at(self, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact base_link pose in map (position (K, 3), rotation (K, 3, 3)) at absolute stamps (s)."""
        return self.plan.pose(np.asarray(stamps, dtype=float) - self.start_stamp)

    def frame_pose_at(self, frame: str, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mount = self.mounts[frame]
        return frame_pose(self.plan.pose, mount.translation, mount.rotation)(
            np.asarray(stamps, dtype=float) - self.start_stamp
        )

    def summary(self) -> str:
        topics = ", ".join(f"{topic} {n}" for topic, n in self.counts.items())
        distance = float(self.plan.arc_length(self.duration))
        z = self.truth_position[:, 2]
        return (
            f"3D world, seed {self.seed}: {len(self.world.objects)} objects, {len(self.world.mesh.faces)} triangles; "
            f"map {self.map_points} points -> {self.map_path}\n"
            f"{self.duration:g} s drive, {distance:.1f} m, z {z.min():.2f} .. {z.max():.2f} m -> {self.log_path}\n"
            f"lidar {self.lidar.rings} rings x {self.lidar.columns} columns at {self.lidar.rate_hz:g} Hz\n"
            f"messages: {topics}"
        )


def _check(duration: float, outage: tuple[float, float] | None, jump: tuple[float, float] | None) -> None:
    if not 1.0 <= duration <= MAX_DURATION:
        raise UserError(f"duration: expected 1 to {MAX_DURATION:g} s, got {duration!r}")
    if outage is not None and not (0.0 <= outage[0] < duration and outage[1] > 0.0):
        raise UserError(f"gnss_outage: expected START:LEN with 0 <= START < {duration:g} s and LEN > 0, got {outage!r}")
    if jump is not None and not (0.0 <= jump[0] < duration and np.isfinite(jump[1])):
        raise UserError(f"gnss_jump: expected T:METRES with 0 <= T < {duration:g} s, got {jump!r}")


def _plain(value):
    """numpy scalars and arrays -> YAML-friendly floats and lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.integer | int):
        return int(value)
    if isinstance(value, np.floating | float):
        return round(float(value), 9) + 0.0  # no -0.0 in the file
    return value


def simulate3d(
    out_dir: str | Path,
    seed: int = 0,
    duration: float = 60.0,
    gnss_outage: tuple[float, float] | None = None,
    gnss_jump: tuple[float, float] | None = None,
    lidar: SpinningLidar | None = None,
    map_voxel: float = 0.1,
    progress: Callable[[str, int, int], None] | None = None,
    scenario: Scenario3d | None = None,
) -> SimWorld3d:
    """Generate a world into `out_dir` (map.pcd, drive.mcap, world.yaml) and return what is known about it.

    `gnss_outage` = (start, length) s: no /gnss fixes then. `gnss_jump` = (t, metres): the fixes are
    `metres` east of the truth for 1 s from t (still reported as RTK fixed). `scenario`: the drive, IMU,
    odometry and ground options (scenario.py); None is the default world.
    """
    _check(duration, gnss_outage, gnss_jump)
    scenario = scenario or Scenario3d()
    scenario.check()
    lidar = lidar or SpinningLidar()
    out_dir = output_folder(out_dir)
    world_rng, map_rng, lidar_rng, imu_rng, gnss_rng, odom_rng, pose_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(7)
    )
    ground = scenario.ground()
    moving = scenario.start_speed > 0.0
    plan = DrivePlan(
        speed=scenario.speed,
        stand_still=0.0 if moving else DrivePlan.stand_still,
        start_speed=scenario.start_speed,
        ground=ground,
    )
    world = build_world(world_rng, loop_polyline(), ground, scenario.open_east_of)
    imu_mount = scenario.imu_mount()
    mounts = {m.frame: m for m in (LIDAR_MOUNT, imu_mount, GNSS_MOUNT)}

    map_xyz = survey_map(world.mesh, map_rng, voxel=map_voxel, ground=ground)
    map_path = write_pcd(out_dir / "map.pcd", map_xyz)

    scene = raycasting_scene(world.mesh.vertices, world.mesh.faces)
    lidar_pose = frame_pose(plan.pose, LIDAR_MOUNT.translation, LIDAR_MOUNT.rotation)
    count = int(np.floor((duration - lidar.scan_time) / lidar.scan_time + 1e-9)) + 1
    scan_times = np.arange(count) * lidar.scan_time
    scans = []
    for k, stamp in enumerate(scan_times):  # one Embree call per sweep, all its rays at once
        scans.append(sweep(scene, lidar, lidar_pose, float(stamp), lidar_rng))
        if progress is not None:
            progress("ray casting", k + 1, count)

    imu_model = scenario.imu_model()
    gnss_model = GnssModel(rate_hz=scenario.gnss_rate_hz)
    imu_t = np.arange(int(np.floor(duration * imu_model.rate_hz + 1e-9)) + 1) / imu_model.rate_hz
    imu = simulate_imu(frame_pose(plan.pose, imu_mount.translation, imu_mount.rotation), imu_t, imu_model, imu_rng)
    gnss_t = np.arange(int(np.floor(duration * gnss_model.rate_hz + 1e-9)) + 1) / gnss_model.rate_hz
    jump = None if gnss_jump is None else (gnss_jump[0], gnss_jump[1], 0.0)
    gnss = simulate_gnss(
        frame_pose(plan.pose, GNSS_MOUNT.translation, GNSS_MOUNT.rotation),
        gnss_t,
        gnss_model,
        DATUM,
        gnss_rng,
        gnss_outage,
        jump,
    )

    odom_t = np.arange(int(np.floor(duration / ODOM_STEP + 1e-9)) + 1) * ODOM_STEP
    position, _ = plan.pose(odom_t)
    odometry = wheel_odometry(plan.planar(odom_t), position, ODOM_STEP, odom_rng, scenario.odom_yaw_drift)
    index = np.arange(0, len(odom_t), int(round(1.0 / (STATE_RATE_HZ * ODOM_STEP))))
    state_t = odom_t[index]
    truth_position, truth_rotation = plan.pose(state_t)
    truth_quaternion = Rotation.from_matrix(truth_rotation).as_quat()

    # The initial pose: near the truth in x, y and yaw; z, roll and pitch from the ground under it.
    direction, yaw_sign = pose_rng.uniform(-np.pi, np.pi), pose_rng.choice([-1.0, 1.0])
    distance, yaw_offset = INITIAL_POSE_OFFSET
    x, y, yaw = plan.planar(INITIAL_POSE_AFTER) + np.array(
        [distance * np.cos(direction), distance * np.sin(direction), yaw_sign * yaw_offset]
    )
    initial_position = np.array([x, y, float(ground.height(x, y))])
    _, true_rotation = plan.pose(np.array([INITIAL_POSE_AFTER]))
    roll, pitch, _ = Rotation.from_matrix(true_rotation[0]).as_euler("xyz")
    initial_quaternion = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_quat()
    covariance = np.diag([0.25, 0.25, 0.01, 0.0025, 0.0025, (np.pi / 12.0) ** 2])  # m^2, rad^2

    log = LogPlan3d(
        start_stamp=START_STAMP,
        mounts=list(mounts.values()),
        state_times=state_t,
        truth_position=truth_position,
        truth_quaternion=truth_quaternion,
        odom_pose=odometry.pose[index],
        odom_velocity=np.stack([odometry.v[index], odometry.w[index]], axis=-1),
        scan_times=scan_times,
        scans=scans,
        scan_time=lidar.scan_time,
        imu_times=imu.t,
        imu_angular_velocity=imu.angular_velocity,
        imu_linear_acceleration=imu.linear_acceleration,
        imu_gyro_var=float(imu_model.per_sample_std(np.array([imu_model.vibration_full_speed]))[0][0] ** 2),
        imu_accel_var=float(imu_model.per_sample_std(np.array([imu_model.vibration_full_speed]))[1][0] ** 2),
        gnss_times=gnss.t,
        gnss_geodetic=gnss.geodetic,
        gnss_variance=np.array(
            [gnss_model.horizontal_noise_std**2, gnss_model.horizontal_noise_std**2, gnss_model.vertical_noise_std**2]
        ),
        initial_pose_time=INITIAL_POSE_AFTER if scenario.initial_pose else None,
        initial_position=initial_position,
        initial_quaternion=initial_quaternion,
        initial_covariance=covariance,
    )
    log_path = out_dir / "drive.mcap"
    counts = write_log(log_path, log, progress)

    description = {
        "seed": seed,
        "duration_s": duration,
        "datum": {"latitude_deg": DATUM[0], "longitude_deg": DATUM[1], "altitude_m": DATUM[2], "frame": "map = ENU"},
        **world.describe(),
        "drive": {
            "loop_length_m": LOOP_LENGTH,
            "speed_m_s": plan.speed,
            "stand_still_s": plan.stand_still,
            "distance_m": float(plan.arc_length(duration)),
        },
        **({"scenario": scenario.changed()} if scenario.changed() else {}),
        "map": {"points": len(map_xyz), "voxel_m": map_voxel, "noise_std_m": 0.015},
        "lidar": {
            "rings": lidar.rings,
            "fov_deg": list(lidar.fov_deg),
            "columns": lidar.columns,
            "rate_hz": lidar.rate_hz,
            "max_range_m": lidar.max_range,
            "range_noise_std_m": lidar.range_noise_std,
        },
        "mounts": {
            m.frame: {"xyz_m": m.translation, "rpy_rad": Rotation.from_matrix(m.rotation).as_euler("xyz")}
            for m in mounts.values()
        },
        "imu": {
            "rate_hz": imu_model.rate_hz,
            "gyro_noise_std_rad_s": imu_model.gyro_noise_std,
            "accel_noise_std_m_s2": imu_model.accel_noise_std,
            "gyro_bias_rad_s": imu.gyro_bias,
            "accel_bias_m_s2": imu.accel_bias,
        },
        "gnss": {
            "rate_hz": gnss_model.rate_hz,
            "horizontal_noise_std_m": gnss_model.horizontal_noise_std,
            "vertical_noise_std_m": gnss_model.vertical_noise_std,
            "outage_s": None if gnss_outage is None else list(gnss_outage),
            "jump": None if gnss_jump is None else {"start_s": gnss_jump[0], "east_m": gnss_jump[1], "length_s": 1.0},
        },
        "odometry": {
            "translation_scale": odometry.translation_scale,
            "heading_drift_deg_per_m": float(np.rad2deg(odometry.heading_drift_per_m)),
        },
    }
    world_yaml = out_dir / "world.yaml"
    world_yaml.write_text(yaml.safe_dump(_plain(description), sort_keys=False))
    return SimWorld3d(
        out_dir=out_dir,
        map_path=Path(map_path),
        log_path=log_path,
        world_yaml=world_yaml,
        world=world,
        plan=plan,
        lidar=lidar,
        imu_model=imu_model,
        gnss_model=gnss_model,
        mounts=mounts,
        imu=imu,
        gnss=gnss,
        start_stamp=START_STAMP,
        scan_stamps=START_STAMP + scan_times,
        truth_t=START_STAMP + state_t,
        truth_position=truth_position,
        truth_quaternion=truth_quaternion,
        map_points=len(map_xyz),
        seed=seed,
        duration=float(duration),
        datum=DATUM,
        gnss_outage=gnss_outage,
        gnss_jump=gnss_jump,
        counts=counts,
        scenario=scenario,
    )

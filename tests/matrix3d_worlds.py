"""The 3D accuracy matrix's worlds (issue 17): simulate3d worlds that differ in what breaks 3D estimators.

Each world is one or two conditions of real 3D logs on top of simulate3d's drive (a loop with a ramp to a raised
yard): starting in motion, IMU mounts (90 deg yaw, upside down, tilted) with lever arms and biases, fast turns,
drifting wheel odometry, a ramp to a sparse 1.2 m platform where most of a scan is ground, 16 to 128 rings, GNSS at 1
to 5 Hz with outages and jumps, no /initialpose; on every world a real IMU (REAL_IMU: averaged samples, vibration
ramping in with speed). Small and coarse so the matrix builds in seconds a world: 22 s
drives, 150-225 columns, a 0.15 m survey map. World seeds differ so no two share a layout; the bundled sample is
seed 0. `build(tmp_path_factory, name)` makes each world once per test session.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from prism_loc.cloud import voxel_downsample
from prism_loc.io.log_reader import open_log
from prism_loc.sim3d.lidar import SpinningLidar
from prism_loc.sim3d.scenario import Scenario3d
from prism_loc.sim3d.simulate import SimWorld3d, simulate3d

# A real IMU on every world (issue 17): means over the sample period, not a 1 ms second difference, and vibration
# whose white-noise density ramps in with speed to fusion3d's default densities (0.02 m/s^2/sqrt(Hz), 0.002
# rad/s/sqrt(Hz): a real IMU's) at 1 m/s; simulate3d's own IMU is 14x quieter per sqrt(Hz).
REAL_IMU = {"imu_averaged": True, "accel_vibration_density": 0.02, "gyro_vibration_density": 0.002}


def real_imu(**changes) -> Scenario3d:
    """A Scenario3d with the matrix's real IMU and `changes`."""
    return Scenario3d(**REAL_IMU, **changes)


DURATION = 20.0  # s: 10 s to settle, then 10 s that count (an 8 s GNSS outage among them)
DATUM = ("datum_latitude=48.2629", "datum_longitude=11.6681", "datum_altitude=480")  # simulate3d's DATUM
VLP16 = SpinningLidar(rings=16, columns=180)  # +-15 deg; 2 deg between columns at 10 Hz


@dataclass(frozen=True)
class MatrixWorld:
    seed: int
    scenario: Scenario3d = field(default_factory=real_imu)
    lidar: SpinningLidar = VLP16
    gnss_outage: tuple[float, float] | None = (10.0, 8.0)  # s: start, length
    gnss_jump: tuple[float, float] | None = (19.0, 2.5)  # s, m east for 1 s
    why: str = ""

    def kwargs(self) -> dict:
        return {"seed": self.seed, "duration": DURATION, "lidar": self.lidar, "map_voxel": 0.15,
                "gnss_outage": self.gnss_outage, "gnss_jump": self.gnss_jump, "scenario": self.scenario}  # fmt: skip


# The issue's world (issue 17): starts at 1.6 m/s, the IMU turned 90 deg and 0.2 m up with biases of 0.03-0.09
# m/s^2 and 0.002-0.004 rad/s, odometry turning 0.01 rad/s, a ramp to a 1.2 m platform with no structure east of it.
ISSUE = real_imu(
    speed=1.6,
    start_speed=1.6,
    imu_xyz=(0.0, 0.0, 0.2),
    imu_rpy_deg=(0.0, 0.0, 90.0),
    gyro_bias=(0.002, -0.003, 0.004),
    accel_bias=(0.03, -0.06, 0.09),
    odom_yaw_drift=0.01,
    yard_height=1.2,
    open_east_of=4.0,
    initial_pose=False,
)

WORLDS: dict[str, MatrixWorld] = {
    "at_rest": MatrixWorld(11, why="simulate3d's defaults: 1 s still, a 1 s start to 1 m/s, IMU turned 90 deg"),
    "in_motion": MatrixWorld(
        12,
        real_imu(speed=1.5, start_speed=1.5, initial_pose=False),
        why="moving at 1.5 m/s from the first sample, the IMU shaking",
    ),
    "fast_turns": MatrixWorld(
        13, real_imu(speed=3.0), lidar=SpinningLidar(rings=16, columns=225), why="3 m/s: 1 rad/s in the corners"
    ),
    "upside_down_imu": MatrixWorld(
        14,
        real_imu(
            imu_xyz=(0.3, 0.1, -0.2),
            imu_rpy_deg=(180.0, 0.0, 90.0),
            gyro_bias=(0.005, -0.005, 0.005),
            accel_bias=(0.1, -0.1, 0.1),
        ),  # fmt: skip
        why="IMU upside down, 0.3 m forward and 0.2 m below base_link, the largest biases",
    ),
    "tilted_imu_1hz": MatrixWorld(
        15,
        real_imu(imu_rpy_deg=(10.0, -15.0, 30.0), gnss_rate_hz=1.0, speed=2.0),
        gnss_outage=(10.0, 10.0),
        gnss_jump=None,
        why="IMU tilted 10 / -15 deg, GNSS at 1 Hz out for 10 s, 2 m/s",
    ),
    "sparse_platform": MatrixWorld(
        16,
        real_imu(yard_height=1.2, open_east_of=4.0, speed=1.5),
        why="a ramp to a 1.2 m platform with no structure east of x = 4 m: 70 % of a scan is ground",
    ),
    "odom_drift": MatrixWorld(
        17, real_imu(odom_yaw_drift=0.01, speed=2.0), why="wheel odometry turning 0.01 rad/s more than the truth"
    ),
    "rings128_wide": MatrixWorld(
        18,
        real_imu(speed=1.5),
        lidar=SpinningLidar(rings=128, fov_deg=(-45.0, 45.0), columns=45),
        why="128 rings over +-45 deg (an OS0-128; 45 columns keep the ray count of 16 x 360)",
    ),
    "issue17": MatrixWorld(19, ISSUE, gnss_jump=(19.0, 3.0), why="everything of the issue's world at once"),
}

_BUILT: dict[tuple[str, str], SimWorld3d] = {}


def build(tmp_path_factory: pytest.TempPathFactory, name: str) -> SimWorld3d:
    """The matrix world `name`, generated on first use in this session."""
    key = (str(tmp_path_factory.getbasetemp()), name)
    if key not in _BUILT:
        _BUILT[key] = simulate3d(tmp_path_factory.mktemp(f"matrix3d_{name}"), **WORLDS[name].kwargs())
    return _BUILT[key]


def ndt3d_start(world: SimWorld3d) -> list[str]:
    """Overrides that seed ndt3d where the log has no /initialpose, so the matrix measures tracking (its global
    localization is benchmarks/global3d.py's): the truth at the first scan, 0.2 m and 0.1 rad off as
    simulate3d's /initialpose is."""
    if world.scenario.initial_pose:
        return []
    position, rotation = world.pose_at(world.scan_stamps[:1])
    yaw = float(np.arctan2(rotation[0, 1, 0], rotation[0, 0, 0]))
    x, y = position[0, :2] + 0.2 * np.array([np.cos(0.7), np.sin(0.7)])
    return ["set_initial_pose=true", f"initial_pose_x={x}", f"initial_pose_y={y}", f"initial_pose_yaw={yaw + 0.1}"]


def ground_share(world: SimWorld3d, scans: np.ndarray, leaf: float = 0.3, clearance: float = 0.3) -> np.ndarray:
    """(K,) fraction of each chosen scan (`scans`: a mask over world.scan_stamps) that is ground once downsampled
    as ndt3d does (`scan_leaf_size` 0.3 m): points put in the map with the true pose at their own time, less than
    `clearance` above the true ground."""
    clouds = [m.msg for m in open_log(world.log_path).messages(["/points"])]
    out = []
    for cloud in (c for c, chosen in zip(clouds, scans, strict=True) if chosen):
        position, rotation = world.frame_pose_at("lidar", cloud.stamp + cloud.time)
        points = position + np.einsum("kij,kj->ki", rotation, cloud.xyz.astype(float))
        points = points[voxel_downsample(points, leaf)]
        height = points[:, 2] - world.plan.ground.height(points[:, 0], points[:, 1])
        out.append(float(np.mean(height < clearance)))
    return np.array(out)

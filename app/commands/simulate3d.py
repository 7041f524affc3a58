"""`simulate3d`: generate a mesh world (map.pcd, world.yaml) and a drive through it (drive.mcap)."""

from __future__ import annotations

import argparse
import math

from app import arg_types
from app.extras import require
from app.progress import stage_progress
from prism_loc.errors import UserError

HELP = (
    "generate a synthetic 3D world: a survey map (PCD) and a ROS 2 MCAP drive with a spinning lidar, IMU, GNSS, "
    "wheel odometry and 6-DoF ground truth"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (created): map.pcd, drive.mcap, world.yaml")
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="random seed (default 0); same seed, same bytes")
    parser.add_argument(
        "--duration", type=arg_types.positive_seconds, default=60.0, help="drive length in s (default 60)"
    )
    parser.add_argument("--gnss-outage", metavar="START:LEN", help="no /gnss fixes from START s for LEN s")
    parser.add_argument("--gnss-jump", metavar="T:METRES", help="/gnss fixes METRES east of the truth for 1 s from T")
    parser.add_argument("--rings", type=arg_types.positive_count, default=16, help="lidar rings (default 16)")
    parser.add_argument(
        "--columns", type=arg_types.positive_count, default=900, help="lidar columns per revolution (default 900)"
    )
    parser.add_argument("--map-voxel", type=float, default=0.1, metavar="M", help="map voxel size in m (default 0.1)")
    parser.add_argument("--fov", metavar="LOW:HIGH", help="lidar vertical field of view in deg (default -15:15)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="M/S", help="cruising speed (default 1; the "
                        "3 m corners turn at speed / 3 rad/s)")  # fmt: skip
    parser.add_argument("--start-speed", type=float, default=0.0, metavar="M/S",
                        help="speed at t = 0 (default 0: 1 s at rest, then a 1 s start); above 0 it starts in motion")  # fmt: skip
    parser.add_argument("--imu-xyz", metavar="X:Y:Z", help="imu position in base_link, m (default 0.05:-0.02:0.25)")
    parser.add_argument("--imu-rpy", metavar="R:P:Y", help="imu roll:pitch:yaw in base_link, deg (default 0:0:90)")
    parser.add_argument("--gyro-bias", metavar="X:Y:Z", help="gyro bias in rad/s (default drawn, 0.003 std)")
    parser.add_argument("--accel-bias", metavar="X:Y:Z", help="accelerometer bias in m/s^2 (default drawn, 0.05 std)")
    parser.add_argument("--odom-yaw-drift", type=float, default=0.0, metavar="RAD/S",
                        help="a turn rate the wheel odometry adds (default 0)")  # fmt: skip
    parser.add_argument("--yard-height", type=float, default=1.0, metavar="M",
                        help="height of the platform the ramp climbs to (default 1)")  # fmt: skip
    parser.add_argument("--ramp-length", type=float, default=8.0, metavar="M", help="ramp length (default 8)")
    parser.add_argument("--open-east-of", type=float, metavar="X",
                        help="no buildings, pillars or trees east of x = X m: a sparse open area")  # fmt: skip
    parser.add_argument("--gnss-rate", type=float, default=5.0, metavar="HZ", help="GNSS fixes per second (default 5)")
    parser.add_argument("--no-initial-pose", action="store_true", help="leave /initialpose out of the log")
    parser.add_argument("--imu-averaged", action="store_true",
                        help="IMU rate and acceleration averaged over the sample period, as a real IMU's (default: "
                        "the value at the stamp)")  # fmt: skip
    parser.add_argument("--accel-vibration", type=float, default=0.0, metavar="M/S^2/SQRT(HZ)",
                        help="white accelerometer noise density from vibration at full speed (default 0; a real "
                        "IMU, fusion3d's default: 0.02)")  # fmt: skip
    parser.add_argument("--gyro-vibration", type=float, default=0.0, metavar="RAD/S/SQRT(HZ)",
                        help="white gyro noise density from vibration at full speed (default 0; fusion3d's default: "
                        "0.002)")  # fmt: skip
    parser.add_argument("--vibration-full-speed", type=float, default=1.0, metavar="M/S",
                        help="speed at which the vibration reaches its density, ramping in from 0 at rest "
                        "(default 1)")  # fmt: skip


def _numbers(text: str | None, option: str, count: int, example: str) -> tuple[float, ...] | None:
    """'A:B:C' -> (A, B, C), all finite, or a UserError naming the option; None -> None."""
    if text is None:
        return None
    parts = text.split(":")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise UserError(f"{option} {text!r}: expected {count} numbers separated by ':', e.g. {example}")
    return values


def run(args: argparse.Namespace) -> int:
    require("simulate3d", "open3d", "trimesh")  # the sim3d extra: one line now, not a traceback mid-world
    from prism_loc.sim3d.lidar import SpinningLidar  # lazy: open3d and trimesh load only for this command
    from prism_loc.sim3d.scenario import Scenario3d
    from prism_loc.sim3d.simulate import simulate3d

    outage = arg_types.number_pair(args.gnss_outage, "--gnss-outage", "START:LEN in seconds", "20:5")
    jump = arg_types.number_pair(args.gnss_jump, "--gnss-jump", "T:METRES (s, m)", "30:2")
    if not 0.01 <= args.map_voxel <= 5.0:
        raise UserError(f"--map-voxel {args.map_voxel!r}: expected 0.01 to 5 m")
    fov = _numbers(args.fov, "--fov", 2, "-45:45") or (-15.0, 15.0)
    if not -90.0 <= fov[0] < fov[1] <= 90.0:
        raise UserError(f"--fov {args.fov!r}: expected LOW < HIGH within -90..90 deg")
    scenario = Scenario3d(
        speed=args.speed,
        start_speed=args.start_speed,
        imu_xyz=_numbers(args.imu_xyz, "--imu-xyz", 3, "0:0:0.2"),
        imu_rpy_deg=_numbers(args.imu_rpy, "--imu-rpy", 3, "180:0:90"),
        gyro_bias=_numbers(args.gyro_bias, "--gyro-bias", 3, "0.004:-0.003:0.005"),
        accel_bias=_numbers(args.accel_bias, "--accel-bias", 3, "0.1:-0.05:0.08"),
        odom_yaw_drift=args.odom_yaw_drift,
        yard_height=args.yard_height,
        ramp_length=args.ramp_length,
        open_east_of=args.open_east_of,
        gnss_rate_hz=args.gnss_rate,
        initial_pose=not args.no_initial_pose,
        imu_averaged=args.imu_averaged,
        accel_vibration_density=args.accel_vibration,
        gyro_vibration_density=args.gyro_vibration,
        vibration_full_speed=args.vibration_full_speed,
    )
    progress = stage_progress()

    world = simulate3d(
        args.out,
        seed=args.seed,
        duration=args.duration,
        gnss_outage=outage,
        gnss_jump=jump,
        lidar=SpinningLidar(rings=args.rings, fov_deg=fov, columns=args.columns),
        map_voxel=args.map_voxel,
        progress=progress,
        scenario=scenario,
    )
    print(world.summary())
    return 0

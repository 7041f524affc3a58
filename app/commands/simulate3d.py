"""`simulate3d`: generate a mesh world (map.pcd, world.yaml) and a drive through it (drive.mcap)."""

from __future__ import annotations

import argparse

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


def run(args: argparse.Namespace) -> int:
    require("simulate3d", "open3d", "trimesh")  # the sim3d extra: one line now, not a traceback mid-world
    from prism_loc.sim3d.lidar import SpinningLidar  # lazy: open3d and trimesh load only for this command
    from prism_loc.sim3d.simulate import simulate3d

    outage = arg_types.number_pair(args.gnss_outage, "--gnss-outage", "START:LEN in seconds", "20:5")
    jump = arg_types.number_pair(args.gnss_jump, "--gnss-jump", "T:METRES (s, m)", "30:2")
    if not 0.01 <= args.map_voxel <= 5.0:
        raise UserError(f"--map-voxel {args.map_voxel!r}: expected 0.01 to 5 m")
    progress = stage_progress()

    world = simulate3d(
        args.out,
        seed=args.seed,
        duration=args.duration,
        gnss_outage=outage,
        gnss_jump=jump,
        lidar=SpinningLidar(rings=args.rings, columns=args.columns),
        map_voxel=args.map_voxel,
        progress=progress,
    )
    print(world.summary())
    return 0

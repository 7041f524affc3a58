"""`simulate2d`: generate a building (Nav2 map.yaml + map.pgm) and a drive through it (drive.mcap)."""

from __future__ import annotations

import argparse

from app import arg_types
from app.progress import stage_progress
from prism_loc.errors import UserError
from prism_loc.sim.clutter import Clutter
from prism_loc.sim.layout import LAYOUTS
from prism_loc.sim.lidar import LidarModel
from prism_loc.sim.simulate import simulate2d

HELP = "generate a synthetic 2D world: a Nav2 map and a ROS 2 MCAP drive with scans, odometry and ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (created): map.yaml, map.pgm, drive.mcap")
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="random seed (default 0); same seed, same bytes")
    parser.add_argument(
        "--duration", type=arg_types.positive_seconds, default=60.0, help="drive length in s (default 60)"
    )
    parser.add_argument("--layout", choices=LAYOUTS, default="rooms", help="building layout (default rooms)")
    parser.add_argument("--scan-gap", metavar="START:LEN", help="no /scan from START s for LEN s (odometry goes on)")
    parser.add_argument(
        "--stand-still",
        type=arg_types.non_negative_seconds,
        default=0.0,
        metavar="S",
        help="s without motion at the start",
    )
    # What real buildings have; each off by default, any combination allowed. Ranges are checked by simulate2d.
    parser.add_argument("--boxes", type=int, default=0, metavar="N", help="N static boxes that are not in the map")
    parser.add_argument("--people", type=int, default=0, metavar="N", help="N people walking (0.25 m discs)")
    parser.add_argument(
        "--glass",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="glass stretches in the corridor walls; FRACTION of the beams reaching them pass through or return max range",
    )
    parser.add_argument(
        "--odom-noise", type=float, default=1.0, metavar="SCALE", help="odometry errors times SCALE (default 1)"
    )
    parser.add_argument(
        "--wheel-slip", type=float, default=0.0, metavar="PER_MIN", help="bursts of wheel slip per minute (0.3-1 s)"
    )
    parser.add_argument(
        "--turn-slip",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="each in-place turn over-counted by the odometry by FRACTION/2 to FRACTION of its angle",
    )
    parser.add_argument(
        "--scan-lag", type=float, default=0.0, metavar="S", help="scans stamped S s after their first beam"
    )
    parser.add_argument(
        "--zero-invalid", action="store_true", help="write invalid returns (NaN, +inf) as 0.0, as some drivers do"
    )
    parser.add_argument("--lidar-rate", type=float, default=10.0, metavar="HZ", help="lidar rotation rate (default 10)")
    parser.add_argument("--lidar-beams", type=int, default=720, metavar="N", help="beams per scan (default 720)")


def run(args: argparse.Namespace) -> int:
    gap = arg_types.number_pair(args.scan_gap, "--scan-gap", "START:LEN in seconds", "20:5")
    if not args.lidar_rate > 0.0:
        raise UserError(f"--lidar-rate: expected a rate in Hz above 0, got {args.lidar_rate:g}")
    lidar = LidarModel(beams=args.lidar_beams, scan_time=1.0 / args.lidar_rate, invalid_as_zero=args.zero_invalid)
    if lidar == LidarModel():
        lidar = None
    progress = stage_progress()

    world = simulate2d(
        args.out,
        seed=args.seed,
        duration=args.duration,
        layout=args.layout,
        scan_gap=gap,
        stand_still=args.stand_still,
        lidar=lidar,
        progress=progress,
        clutter=Clutter(boxes=args.boxes, people=args.people, glass_miss=args.glass),
        odometry_noise_scale=args.odom_noise,
        wheel_slip=args.wheel_slip,
        turn_slip=args.turn_slip,
        scan_lag=args.scan_lag,
    )
    print(world.summary())
    return 0

"""`simulate2d`: generate a building (Nav2 map.yaml + map.pgm) and a drive through it (drive.mcap)."""

from __future__ import annotations

import argparse
import sys

from tqdm import tqdm

from app import arg_types
from prism_loc.errors import UserError
from prism_loc.sim.layout import LAYOUTS
from prism_loc.sim.simulate import simulate2d

HELP = "generate a synthetic 2D world: a Nav2 map and a ROS 2 MCAP drive with scans, odometry and ground truth"


def parse_gap(text: str) -> tuple[float, float]:
    """'START:LEN' (s) -> (start, length)."""
    start, sep, length = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return float(start), float(length)
    except ValueError:
        raise UserError(f"--scan-gap {text!r}: expected START:LEN in seconds, e.g. 20:5") from None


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


def run(args: argparse.Namespace) -> int:
    gap = parse_gap(args.scan_gap) if args.scan_gap else None
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(
                total=total, desc=stage, unit="msg" if stage == "writing" else "scan", file=sys.stderr
            )
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    world = simulate2d(
        args.out,
        seed=args.seed,
        duration=args.duration,
        layout=args.layout,
        scan_gap=gap,
        stand_still=args.stand_still,
        progress=progress,
    )
    print(world.summary())
    return 0

"""Studio command-line options (the command line with no subcommand)."""

from __future__ import annotations

import argparse

from app import arg_types
from app.backend_choice import BACKEND_HELP


def add_studio_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", help="map.yaml (Nav2) or .pcd; default: the bundled sample")
    parser.add_argument("--log", help="ROS 2 .mcap / rosbag2 folder / .db3 / ROS 1 .bag; default: the bundled sample")
    parser.add_argument("--backend", default=None, help=f"{BACKEND_HELP[:-1]}; with --sample, the sample's own)")
    parser.add_argument(
        "--sample",
        choices=("2d", "3d"),
        help="open a bundled world: 2d (laser2d on a Nav2 map, the default) or 3d (ndt3d on a .pcd map)",
    )
    parser.add_argument("--params", help="parameter YAML (ours, or a nav2 params file)")
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 exposes it)"
    )
    parser.add_argument(
        "--port", type=arg_types.port, default=8080, help="port (default 8080; the next free one if taken)"
    )
    parser.add_argument(
        "--data-root",
        action="append",
        default=[],
        metavar="FOLDER",
        help="a folder whose maps and logs the page may open (repeatable; default: the folders of --map and --log)",
    )
    arg_types.add_max_map_cells(parser)
    parser.add_argument(
        "--share", action="store_true", help="show viser's share button (it opens a public tunnel to this studio)"
    )
    parser.add_argument(
        "--topic",
        dest="studio_topics",
        action="append",
        default=[],
        metavar="ROLE=TOPIC",
        help="name the topic of a role (scan, odom, tf, initialpose, map, reference, ...); default: found by type",
    )
    parser.add_argument(
        "--connect",
        metavar="URL",
        help="localize live on a robot: its foxglove_bridge's ws://HOST:8765 (with --map; see docs/live.md)",
    )
    parser.add_argument(
        "--record-to", metavar="FILE", help="with --connect: record the robot's stream to this new .mcap as it arrives"
    )
    parser.add_argument(
        "--publish",
        action="store_true",
        help="with --connect: also publish our pose (/prism_loc/amcl_pose) and /diagnostics to the robot",
    )
    # dests differ from the headless commands' own --seed / --topic, which a subcommand would otherwise overwrite
    parser.add_argument(
        "--seed",
        dest="studio_seed",
        metavar="N",
        type=arg_types.seed,
        default=0,
        help="random seed of the filter (default 0)",
    )


def run_studio(args: argparse.Namespace) -> int:
    from app.studio.server import serve  # imported here so headless commands never load viser

    return serve(args)

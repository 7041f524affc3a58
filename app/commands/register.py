"""`register --target MAP.pcd --source SCAN.pcd`: align one cloud to another by NDT (prism_loc.ndt.registration).

The target's voxel map is built first and timed alone (`build_ms`: the map and its hash, as PCL's
setInputTarget builds its grid and kd-tree before align() is timed); `align_ms` is Newton's method alone. Loading
numba's kernel (once per process) is timed apart, `kernel_load_ms`. The source
is voxel-downsampled (`--leaf`, the first point of each voxel) before it is aligned; the target is used as read.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from prism_loc.cloud.preprocess import voxel_downsample
from prism_loc.errors import UserError
from prism_loc.maps.pcd import read_pcd
from prism_loc.ndt.euler import pose_matrix
from prism_loc.ndt.registration import DEFAULT_RESOLUTION, NEIGHBOURHOODS, NdtRegistrationParams, register, warm_up
from prism_loc.ndt.voxel_map import NdtVoxelMap

HELP = "align a source .pcd to a target .pcd by 6-DoF NDT (Newton's method); prints the target <- source transform"


def _positive_metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a length in m, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite length > 0 m, got {text}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = NdtRegistrationParams()
    parser.add_argument("--target", required=True, metavar="MAP.pcd", help="the cloud aligned to (the NDT map)")
    parser.add_argument("--source", required=True, metavar="SCAN.pcd", help="the cloud moved onto the target")
    parser.add_argument("--init", nargs=6, type=_finite, metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                        help="initial target <- source pose: m and rad, ROS roll-pitch-yaw (default identity)")  # fmt: skip
    parser.add_argument("--resolution", type=_positive_metres, default=DEFAULT_RESOLUTION,
                        help=f"NDT voxel edge in m (default {DEFAULT_RESOLUTION}, PCL's)")  # fmt: skip
    parser.add_argument("--leaf", type=_positive_metres, default=0.1,
                        help="voxel filter of the source in m (default 0.1)")  # fmt: skip
    parser.add_argument("--neighbours", type=int, choices=NEIGHBOURHOODS, default=defaults.neighbours,
                        help="voxels each point is scored against: 27 = within one resolution (PCL's radius search), "
                        f"7 = own + face neighbours, 1 = own (default {defaults.neighbours})")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON line instead of text")


def _cloud(path: str, option: str) -> np.ndarray:
    """The (M, 3) points of a .pcd; any other file is refused by its suffix, before its bytes are read as a PCD."""
    suffix = Path(path).suffix.lower()
    if suffix != ".pcd":
        grid = " (a Nav2 map is a 2D grid; register aligns 3D clouds)" if suffix in (".yaml", ".yml", ".pgm") else ""
        raise UserError(f"{path}: {option} expects a .pcd point cloud, got {suffix or 'no suffix'}{grid}")
    return read_pcd(path).xyz.astype(np.float64)


def run(args: argparse.Namespace) -> int:
    target = _cloud(args.target, "--target")
    source = _cloud(args.source, "--source")
    if len(source) == 0:
        raise UserError(f"{args.source}: source cloud: no finite points to align")
    source = source[voxel_downsample(source, args.leaf)]
    params = NdtRegistrationParams(neighbours=args.neighbours)
    initial = np.eye(4) if args.init is None else pose_matrix(np.array(args.init), "rpy")

    start = time.perf_counter()
    try:
        ndt_map = NdtVoxelMap.build(target, args.resolution)
    except ValueError as exc:
        raise UserError(f"{args.target}: target cloud: {exc}") from None
    if len(ndt_map) == 0:
        raise UserError(
            f"{args.target}: target cloud: no voxel of {args.resolution} m holds >= {ndt_map.min_points} points; "
            "try a larger --resolution"
        )
    ndt_map.hash_index  # noqa: B018 (built on first use; part of the map's build, as PCL's kd-tree)
    build_ms = (time.perf_counter() - start) * 1e3
    start = time.perf_counter()
    warm_up(ndt_map, params)  # numba's kernel, loaded from its cache (compiled on the first run ever)
    kernel_ms = (time.perf_counter() - start) * 1e3
    start = time.perf_counter()
    result = register(ndt_map, source, initial, params)
    align_ms = (time.perf_counter() - start) * 1e3

    if args.json:
        print(json.dumps({
            "transform": [float(v) for v in result.transform.ravel()],
            "score": result.score,
            "iterations": result.iterations,
            "converged": result.converged,
            "build_ms": round(build_ms, 3),
            "align_ms": round(align_ms, 3),
            "kernel_load_ms": round(kernel_ms, 3),
        }))  # fmt: skip
        return 0
    print("transform (target <- source):")
    for row in result.transform:
        print("  " + " ".join(f"{v:12.8f}" for v in row))
    state = "converged" if result.converged else f"not converged after {params.max_iterations}"
    print(f"score       {result.score:.3f}  ({result.pairs} point-voxel pairs)")
    print(f"iterations  {result.iterations}  ({state})")
    print(f"build_ms    {build_ms:.1f}  ({len(target)} target points -> {len(ndt_map)} voxels of {args.resolution} m)")
    print(f"align_ms    {align_ms:.1f}  ({len(source)} source points after the {args.leaf} m voxel filter)")
    print(f"kernel_ms   {kernel_ms:.1f}  (loading the score kernel, once per process; in neither time above)")
    return 0

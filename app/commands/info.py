"""`info PATH`: what is in a log (.mcap, rosbag2 folder, .db3, .bag), a Nav2 map.yaml, or a .pcd cloud.

A topic's rate is its mean message interval inverted, (count - 1) / (last - first) over that topic's own
first and last log times (3 messages 0.1 s apart: 10 Hz, not 3 / 0.2 s = 15 Hz; a count over the whole
log's duration also undercounts a topic that starts late). The per-topic times come from
`LogReader.topic_times()`: for an MCAP file its message indexes (the log time of each message, per chunk
and channel, read only for the chunks that can hold a channel's first or last message); for other formats,
and MCAP files without message indexes, a scan of the log times that decodes no message.

`--resolution R` on a .pcd adds the NDT map ndt3d would build from the cloud at R m voxels (prism_loc.ndt, with
ndt3d's `ndt_min_points_per_voxel` and `ndt_eigen_ratio` defaults): the voxels kept, their points, the share that
are planar and how long the build took. A voxel is planar when planarity (l2 - l1) / l3 of its eigenvalues
l1 <= l2 <= l3 is the largest of the three dimensionality features, linearity (l3 - l2) / l3, planarity and
scattering l1 / l3, which sum to 1 (Demantke et al. 2011, Weinmann et al. 2015): walls and ground are planar,
poles and edges linear, foliage scattered. A map with few planar voxels gives NDT little to hold on to.
"""

from __future__ import annotations

import argparse
import math
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from app import arg_types
from prism_loc.errors import UserError
from prism_loc.io.log_reader import LogReader, open_log

HELP = "describe a log (topics, types, counts, time span), a Nav2 map.yaml or a PCD point cloud"

EPOCH_SANE = 1.0e8  # s; a log time beyond 1973 is wall-clock time worth showing as a UTC date, not sim time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="a .mcap, rosbag2 folder, .db3, .bag, Nav2 map .yaml or .pcd file")
    parser.add_argument(
        "--resolution",
        type=_resolution,
        metavar="R",
        help="with a .pcd: also summarise the NDT map built from it at R m voxels (ndt3d's ndt_resolution, 1.0)",
    )
    arg_types.add_max_map_cells(parser)


def _resolution(text: str) -> float:
    """A voxel edge in m: finite and > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a voxel edge in m, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite voxel edge > 0 m, got {text}")
    return value


def _aligned(rows: list[tuple[str, str]]) -> list[str]:
    width = max(len(key) for key, _ in rows)
    return [f"{key:<{width}}  {value}" for key, value in rows]


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]], right: set[int]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = []
    for row in [header, *rows]:
        cells = [
            cell.rjust(w) if i in right else cell.ljust(w) for i, (cell, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
    return lines


def _time(t: float) -> str:
    if t < EPOCH_SANE:
        return f"{t:.6f} s"
    date = datetime.fromtimestamp(t, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
    return f"{t:.6f} s  ({date} UTC)"


def describe_log(reader: LogReader) -> list[str]:
    index = reader.index
    total = sum(info.count for info in index.topics.values())
    lines = _aligned(
        [
            ("log", index.path),
            ("format", index.format),
            ("start", _time(index.start)),
            ("end", _time(index.end)),
            ("duration", f"{index.duration:.3f} s"),
            ("messages", str(total)),
        ]
    )
    times = reader.topic_times()
    rows = []
    for info in index.topics.values():
        rate = "-"
        first, last = times.get(info.name, (0.0, 0.0))
        if info.count > 1 and last > first:
            hz = (info.count - 1) / (last - first)
            rate = f"{hz:.1f} Hz" if hz >= 1.0 else f"{hz:.3f} Hz"
        note = "unsupported" if info.name in reader.unsupported_topics else ""
        rows.append((info.name, info.ros_type, str(info.count), rate, note))
    lines += ["", *_table(("topic", "type", "count", "rate", ""), rows, right={2, 3})]
    if reader.unsupported_topics:
        skipped = ", ".join(
            f"{name} ({index.topics[name].ros_type}, {n} message{'s' if n != 1 else ''})"
            for name, n in reader.unsupported_topics.items()
        )
        lines += ["", f"unsupported, not read: {skipped}"]
    lines += [f"note: {note}" for note in index.notes]
    lines += [f"skipped: {line}" for line in reader.skipped_summary()]  # messages read while indexing
    return lines


def describe_map(path: Path, max_cells: int | None = None) -> list[str]:
    from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS, load_map_yaml

    grid = load_map_yaml(path, max_cells=max_cells or DEFAULT_MAX_MAP_CELLS)
    cells = grid.width * grid.height
    free, occupied, unknown = int(grid.free.sum()), int(grid.occupied.sum()), int(grid.unknown.sum())

    def share(n: int) -> str:
        return f"{n} ({100.0 * n / cells:.1f} %)" if cells else str(n)

    x, y, yaw = grid.origin
    return _aligned(
        [
            ("map", str(path)),
            (
                "size",
                f"{grid.width} x {grid.height} cells, {grid.width * grid.resolution:.2f} x {grid.height * grid.resolution:.2f} m",
            ),
            ("resolution", f"{grid.resolution:g} m/cell"),
            ("origin", f"x {x:.3f} m, y {y:.3f} m, yaw {yaw:.4f} rad"),
            ("frame", grid.frame_id),
            ("free", share(free)),
            ("occupied", share(occupied)),
            ("unknown", share(unknown)),
        ]
    )


def describe_pcd(path: Path, resolution: float | None = None) -> list[str]:
    from prism_loc.maps.pcd import read_pcd

    cloud = read_pcd(path)
    rows = [
        ("cloud", str(path)),
        ("format", cloud.data_format),
        ("points", f"{len(cloud)}" + (f" ({cloud.dropped_nan} non-finite dropped)" if cloud.dropped_nan else "")),
        ("fields", " ".join(cloud.fields)),
    ]
    if len(cloud):
        lo, hi = cloud.bounds
        for axis, a, b in zip("xyz", lo, hi, strict=True):
            rows.append((f"{axis} bounds", f"[{a:.3f}, {b:.3f}] m  (extent {b - a:.3f} m)"))
    if resolution is not None:
        rows += ndt_summary(cloud.xyz, resolution)
    return _aligned(rows)


def ndt_summary(points: np.ndarray, resolution: float) -> list[tuple[str, str]]:
    """Rows describing the NDT voxel map of (N, 3) points (m) at `resolution` (m), built as ndt3d builds it."""
    from prism_loc.ndt.voxel_map import NdtVoxelMap
    from prism_loc.ndt3d.params import Ndt3dParams

    defaults = Ndt3dParams()
    min_points, eigen_ratio = defaults.ndt_min_points_per_voxel, defaults.ndt_eigen_ratio
    xyz = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    began = time.perf_counter()
    try:
        ndt = NdtVoxelMap.build(xyz, resolution, min_points=min_points, eigen_ratio=eigen_ratio)
    except ValueError as exc:  # e.g. a cloud too far from the origin for the voxel keys at this resolution
        raise UserError(f"--resolution {resolution:g}: {exc}") from None
    build_ms = 1e3 * (time.perf_counter() - began)
    occupied = len(np.unique(np.floor(xyz / resolution), axis=0)) if len(xyz) else 0
    voxels = len(ndt)
    rows = [
        (
            "ndt voxels",
            f"{voxels} at {resolution:g} m ({occupied - voxels} of {occupied} occupied voxels had fewer than "
            f"{min_points} points; eigen ratio {eigen_ratio:g})",
        )
    ]
    if voxels:
        lam = ndt.raw_eigenvalues  # (V, 3) ascending
        features = np.stack([lam[:, 2] - lam[:, 1], lam[:, 1] - lam[:, 0], lam[:, 0]], axis=1) / lam[:, 2:3]
        planar = int(np.count_nonzero(features.argmax(axis=1) == 1))
        kept = int(ndt.counts.sum())
        rows += [
            (
                "ndt points/voxel",
                f"median {np.median(ndt.counts):g}, min {ndt.counts.min()}, max {ndt.counts.max()} "
                f"({kept} of {len(xyz)} points in kept voxels)",
            ),
            ("ndt planar", f"{100.0 * planar / voxels:.1f} % of voxels ({planar})"),
        ]
    rows.append(("ndt build", f"{build_ms:.0f} ms"))
    return rows


def describe(path: str | Path, max_cells: int | None = None, resolution: float | None = None) -> list[str]:
    """The lines `info` prints for `path`, chosen by what the path is (a map of at most `max_cells` cells; a .pcd
    with its NDT map at `resolution` m)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".pcd":
        return describe_pcd(p, resolution)
    if resolution is not None:
        raise UserError(f"--resolution: applies to a .pcd point cloud, not {p}")
    if suffix in (".yaml", ".yml") and p.name != "metadata.yaml":
        return describe_map(p, max_cells)
    with open_log(p) as reader:
        return describe_log(reader)


def run(args: argparse.Namespace) -> int:
    print("\n".join(describe(args.path, max_cells=args.max_map_cells, resolution=args.resolution)))
    return 0

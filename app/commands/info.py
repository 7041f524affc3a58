"""`info PATH`: what is in a log (.mcap, rosbag2 folder, .db3, .bag), a Nav2 map.yaml, or a .pcd cloud.

A topic's rate is its mean message interval inverted, (count - 1) / (last - first) over that topic's own
first and last log times (3 messages 0.1 s apart: 10 Hz, not 3 / 0.2 s = 15 Hz; a count over the whole
log's duration also undercounts a topic that starts late). The per-topic times come from
`LogReader.topic_times()`: for an MCAP file its message indexes (the log time of each message, per chunk
and channel, read only for the chunks that can hold a channel's first or last message); for other formats,
and MCAP files without message indexes, a scan of the log times that decodes no message.
"""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from app import arg_types
from prism_loc.io.log_reader import LogReader, open_log

HELP = "describe a log (topics, types, counts, time span), a Nav2 map.yaml or a PCD point cloud"

EPOCH_SANE = 1.0e8  # s; a log time beyond 1973 is wall-clock time worth showing as a UTC date, not sim time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="a .mcap, rosbag2 folder, .db3, .bag, Nav2 map .yaml or .pcd file")
    arg_types.add_max_map_cells(parser)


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


def describe_pcd(path: Path) -> list[str]:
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
    return _aligned(rows)


def describe(path: str | Path, max_cells: int | None = None) -> list[str]:
    """The lines `info` prints for `path`, chosen by what the path is (a map of at most `max_cells` cells)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml") and p.name != "metadata.yaml":
        return describe_map(p, max_cells)
    if suffix == ".pcd":
        return describe_pcd(p)
    with open_log(p) as reader:
        return describe_log(reader)


def run(args: argparse.Namespace) -> int:
    print("\n".join(describe(args.path, max_cells=args.max_map_cells)))
    return 0

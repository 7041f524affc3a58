"""Replay speed of fusion3d on the bundled 3D sample: log seconds per wall second (faster than real time when > 1).

Run on demand: `python benchmarks/fusion3d.py [--repeats 3] [--log maps/sample3d/drive.mcap --map maps/sample3d/map.pcd]`.
Each repeat opens a Session as `evaluate` does (IMU 200 Hz, RTK 5 Hz, 10 Hz lidar registered against the map's NDT
voxels) and replays it to the end; the wall time covers decoding, the replay and the filter, not the session's
opening (map read, NDT voxel map build, the numba kernel's load), which is printed apart. Also printed: the median
and p95 of `update_ms` over the NDT updates (deskew + downsample + registration + the ESKF update), and the
replay's process time (CPU: the column to compare on the shared machine, where wall time measures the load).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from prism_loc.replay.open_session import open_session  # noqa: E402

DATUM = ("datum_latitude=48.2629", "datum_longitude=11.6681", "datum_altitude=480")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", default=str(ROOT / "maps" / "sample3d" / "drive.mcap"))
    parser.add_argument("--map", default=str(ROOT / "maps" / "sample3d" / "map.pcd"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", action="append", default=[], help="parameter override key=value")
    args = parser.parse_args()
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min), {os.cpu_count()} cores")
    rates, cpu_rates = [], []
    for k in range(args.repeats):
        start = time.perf_counter()
        session = open_session(args.log, map_path=args.map, backend="fusion3d", overrides=[*DATUM, *args.set])
        opened, cpu_start = time.perf_counter(), time.process_time()
        session.run_to_end()
        wall, cpu = time.perf_counter() - opened, time.process_time() - cpu_start
        updates = session.update_arrays()
        ndt_ms = np.array([u.update_ms for u in session.updates if u.update_ms > 1.0])  # GNSS updates are < 1 ms
        rates.append(session.duration / wall)
        cpu_rates.append(session.duration / cpu)
        print(
            f"run {k + 1}: open {opened - start:.2f} s, replay {wall:.2f} s wall for {session.duration:.2f} s of log "
            f"= {session.duration / wall:.2f}x real time ({cpu:.2f} s CPU = {session.duration / cpu:.2f}x); "
            f"{len(updates.stamp)} updates, NDT update_ms median "
            f"{np.median(ndt_ms):.1f} p95 {np.percentile(ndt_ms, 95):.1f}"
        )
    print(f"log seconds / wall seconds: median {np.median(rates):.2f}x; log seconds / CPU seconds: median "
          f"{np.median(cpu_rates):.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()

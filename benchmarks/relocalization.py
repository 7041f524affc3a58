"""Whole-map search time of the branch-and-bound matcher (global relocalization) on two map sizes.

Run on demand: `python benchmarks/relocalization.py [--repeats 3]`. Prints, per map (30 m x 20 m and
100 m x 100 m at 0.05 m) and per number of candidates K, the median search time, the nodes scored, the
yaws searched (Hess eq. 7 from the scan's farthest point) and how far the best candidate is from the truth.
Targets on the project's 2-core machine, K = 5 and the default parameters: <= 0.05 s and <= 0.3 s (issue 22; were 0.5 and 3 s).

The worlds are the simulator's "rooms" buildings (irregular furnished rooms on a corridor with pillars):
one for the small map, a 4 x 6 tiling of buildings with different seeds, cropped, for the large one. The
scan: 720 beams ray cast from the centre of a room, 12 m range, 0.01 m range noise. The pyramid is built
once per map (its time is printed separately: it is paid when the map is loaded, not per search). "search s"
is wall time, "cpu s" process time: on a machine shared with other jobs the second is the one to compare.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prism_loc.geometry import wrap_angle  # noqa: E402
from prism_loc.maps.occupancy import OccupancyGrid  # noqa: E402
from prism_loc.relocalization.bbs import BranchAndBoundMatcher  # noqa: E402
from prism_loc.relocalization.params import RelocalizationParams  # noqa: E402
from prism_loc.sim.layout import build_layout  # noqa: E402
from prism_loc.sim.raycast import cast_rays  # noqa: E402

RES = 0.05  # m / cell
BEAMS = 720
RANGE_MAX = 12.0  # m
RANGE_NOISE_STD = 0.01  # m
TARGETS = {"30 x 20 m": 0.05, "100 x 100 m": 0.3}  # s, whole-map search, default parameters (issue 22; was 0.5 / 3)


def tiled_map(rows: int, cols: int, height: int, width: int) -> tuple[OccupancyGrid, np.ndarray]:
    """Buildings of different seeds side by side, cropped to (height, width) cells; and a pose in one room."""
    canvas = np.full((max(height, rows * 400), max(width, cols * 540)), -1, dtype=np.int8)
    start = None
    for i in range(rows):
        for j in range(cols):
            building = build_layout("rooms", np.random.default_rng(100 + i * cols + j))
            data = building.grid.data
            canvas[i * 400 : i * 400 + data.shape[0], j * 540 : j * 540 + data.shape[1]] = data
            if start is None:
                r0, c0, r1, c1 = building.room(building.start_room).box
                start = np.array([(c0 + c1) / 2 * RES, (r0 + r1) / 2 * RES, 0.7])
    return OccupancyGrid(canvas[:height, :width], RES, np.zeros(3)), start


def scan_at(grid: OccupancyGrid, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    angles = np.linspace(-np.pi, np.pi, BEAMS, endpoint=False)
    ranges = cast_rays(grid, np.tile(pose[:2], (BEAMS, 1)), pose[2] + angles, RANGE_MAX)
    ranges = ranges + rng.normal(0.0, RANGE_NOISE_STD, BEAMS)
    ok = np.isfinite(ranges)
    return np.stack([ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])], axis=-1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    worlds = {"30 x 20 m": tiled_map(1, 1, 400, 600), "100 x 100 m": tiled_map(6, 4, 2000, 2000)}
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min), {os.cpu_count()} cores")
    print(
        f"{'map':<12} {'cells':>10} {'build s':>8} {'K':>3} {'search s':>9} {'cpu s':>6} {'target':>7} {'nodes':>9} {'yaws':>5} "
        f"{'points':>6} {'best':>5} {'err m':>6} {'err rad':>7}"
    )
    for name, (grid, truth) in worlds.items():
        points = scan_at(grid, truth, rng)
        start = time.perf_counter()
        matcher = BranchAndBoundMatcher(RelocalizationParams(), grid, reach=RANGE_MAX)
        build_s = time.perf_counter() - start
        for top_k in (1, RelocalizationParams().bbs_top_k):
            results, cpu = [], []
            for _ in range(args.repeats):
                begin = time.process_time()
                results.append(matcher.match(points, top_k=top_k))
                cpu.append(time.process_time() - begin)
            seconds = float(np.median([r.search_time_s for r in results]))
            best = results[0]
            error_m = float(np.hypot(*(best.poses[0, :2] - truth[:2])))
            error_rad = abs(float(wrap_angle(best.poses[0, 2] - truth[2])))
            target = f"{TARGETS[name]:.2f}" if top_k == RelocalizationParams().bbs_top_k else "-"
            print(
                f"{name:<12} {grid.width * grid.height:>10,} {build_s:>8.2f} {top_k:>3} {seconds:>9.3f} {np.median(cpu):>6.3f} {target:>7} "
                f"{best.nodes_evaluated:>9,} {best.yaw_count:>5} {best.points_used:>6} {best.scores[0]:>5.2f} "
                f"{error_m:>6.3f} {error_rad:>7.4f}"
            )


if __name__ == "__main__":
    main()

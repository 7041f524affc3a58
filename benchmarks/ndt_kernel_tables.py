"""What the NDT kernel's per-map tables cost to build, and what a registration costs with them cached.

Run on demand: `python benchmarks/ndt_kernel_tables.py [--repeats 5]`. Prints, per map size and neighbourhood,
the median time to build `score_numba.FusedScore` (the voxel hash and the neighbour lists of every voxel a point
can fall in) and the median `register` time once they are cached (registration.py keeps them per map, so a
fusion3d replay builds them once, not once per scan).

Synthetic ground maps: points over a square of side 50 / 100 / 200 m, 1 m voxels, 2,000 source points offset by
(0.2, 0.1, 0) m.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prism_loc.ndt.radius_score import RADIUS_NEIGHBOURS  # noqa: E402
from prism_loc.ndt.registration import NdtRegistrationParams, register, warm_up  # noqa: E402
from prism_loc.ndt.score_numba import FusedScore  # noqa: E402
from prism_loc.ndt.voxel_map import NdtVoxelMap  # noqa: E402


def ground(rng: np.random.Generator, side: float) -> np.ndarray:
    n = int(25 * side * side)  # 25 points per m^2
    return np.column_stack([rng.uniform(0, side, n), rng.uniform(0, side, n), rng.normal(0, 0.05, n)])


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print("| map side (m) | voxels | neighbours | tables build (ms) | register, tables cached (ms) |")
    print("| --- | --- | --- | --- | --- |")
    for side in (50.0, 100.0, 200.0):
        points = ground(rng, side)
        ndt_map = NdtVoxelMap.build(points, 1.0)
        source = points[rng.choice(len(points), 2000, replace=False)] + np.array([0.2, 0.1, 0.0])
        for neighbours in (1, 7, RADIUS_NEIGHBOURS):
            params = NdtRegistrationParams(neighbours=neighbours)
            warm_up(ndt_map, params)  # compiles (or loads) the kernel and caches this map's tables
            build = median_ms(lambda m=ndt_map, k=neighbours: FusedScore(m, k), args.repeats)
            align = median_ms(lambda m=ndt_map, p=params, s=source: register(m, s, None, p), args.repeats)
            print(f"| {side:.0f} | {len(ndt_map)} | {neighbours} | {build:.1f} | {align:.1f} |")


if __name__ == "__main__":
    main()

"""NDT voxel map build time and NDT score time (single pose with derivatives; 500 poses batched).

Run on demand: `python benchmarks/ndt_voxel_map.py [--repeats 10]`. Prints a table of median and p95 wall times
and the median process (CPU) time; on the shared 2-core machine the CPU column is the one to compare.
Targets: a 300,000-point map builds in < 1 s; ndt3d's sensor update is <= 50 ms at 500 particles x 2000 points.

Synthetic world: 300,000 points on the surfaces of a 100 m x 100 m block of 5 m x 5 m x 10 m buildings on a
street grid (ground + facades), 2 cm noise. Real data (skipped when ../shared/data is absent): the hdl_localization
501 map (62,863 points) and the ndt_omp scan pair (map from 251370668.pcd, 69,088 points; 2000 points of
251371071.pcd scored around small_gicp's alignment).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prism_loc.maps.pcd import read_pcd  # noqa: E402
from prism_loc.ndt.batch_score import score_poses  # noqa: E402
from prism_loc.ndt.euler import pose_vector  # noqa: E402
from prism_loc.ndt.score import score_derivatives  # noqa: E402
from prism_loc.ndt.voxel_map import NdtVoxelMap  # noqa: E402

try:
    import numba  # noqa: F401

    BATCH_BACKENDS = ("numpy", "numba")
except ImportError:
    BATCH_BACKENDS = ("numpy",)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
PARTICLES, SCAN_POINTS = 500, 2000


def city(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points on ground and building facades (5 m x 5 m x 10 m blocks every 10 m) over 100 m x 100 m."""
    n_ground = n // 3
    ground = np.c_[rng.uniform(-50, 50, (n_ground, 2)), np.zeros(n_ground)]
    k = n - n_ground
    cx, cy = (rng.integers(-5, 5, (2, k)) * 10 + 2.5).astype(float)
    side = rng.integers(0, 4, k)
    t, z = rng.uniform(-2.5, 2.5, k), rng.uniform(0, 10, k)
    dx = np.select([side == 0, side == 1], [np.full(k, 2.5), np.full(k, -2.5)], t)
    dy = np.select([side == 2, side == 3], [np.full(k, 2.5), np.full(k, -2.5)], t)
    facades = np.c_[cx + dx, cy + dy, z]
    return np.concatenate([ground, facades]) + rng.normal(0, 0.02, (n, 3))


def timed(fn, repeats: int) -> tuple[float, float, float]:
    """(median wall, p95 wall, median CPU) in ms."""
    fn()  # warm up (hash build, page faults)
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return 1e3 * np.median(wall), 1e3 * np.percentile(wall, 95), 1e3 * np.median(cpu)


def particles_around(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    spread = np.array([0.3, 0.3, 0.05, 0.01, 0.01, 0.1])  # m, rad: a converging particle cloud
    return pose + rng.normal(size=(PARTICLES, 6)) * spread


def batched_rows(m: NdtVoxelMap, pts: np.ndarray, poses: np.ndarray, data: str, repeats: int) -> list:
    rows = []
    for backend in BATCH_BACKENDS:
        for nb in (1, 7):
            name = f"batched {PARTICLES} x {SCAN_POINTS}, {nb} voxel, {backend}"
            run = lambda n=nb, b=backend: score_poses(m, pts, poses, neighbours=n, backend=b)  # noqa: E731
            rows.append((name, data, timed(run, repeats)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, str, tuple[float, float, float]]] = []

    synthetic = city(rng, 300_000)
    for res in (1.0, 2.0):
        m = NdtVoxelMap.build(synthetic, res)
        rows.append(
            (
                f"build 300,000 pts, res {res:g} m",
                f"{len(m)} voxels",
                timed(lambda r=res: NdtVoxelMap.build(synthetic, r), args.repeats),
            )
        )
    m = NdtVoxelMap.build(synthetic, 1.0)
    scan = city(rng, SCAN_POINTS)
    poses = particles_around(np.zeros(6), rng)
    for nb in (1, 7):
        rows.append(
            (
                f"score + grad + Hessian, {SCAN_POINTS} pts, {nb} voxel",
                "synthetic",
                timed(lambda n=nb: score_derivatives(m, scan, poses[0], neighbours=n), args.repeats),
            )
        )
    rows += batched_rows(m, scan, poses, "synthetic", args.repeats)

    if DATA.is_dir():
        hdl = read_pcd(DATA / "hdl-501-map" / "hdl_501_filtered_map.pcd").xyz.astype(np.float64)
        for res in (1.0, 2.0):
            rows.append(
                (
                    f"build hdl-501 map {len(hdl):,} pts, res {res:g} m",
                    f"{len(NdtVoxelMap.build(hdl, res))} voxels",
                    timed(lambda r=res: NdtVoxelMap.build(hdl, r), args.repeats),
                )
            )
        folder = DATA / "ndt-omp-scans"
        target = read_pcd(folder / "251370668.pcd").xyz.astype(np.float64)
        source = read_pcd(folder / "251371071.pcd").xyz.astype(np.float64)
        ref = pose_vector(np.loadtxt(folder / "T_target_source_from_small_gicp.txt"))
        m = NdtVoxelMap.build(target, 1.0)
        rows.append(
            (
                f"build ndt_omp scan {len(target):,} pts, res 1 m",
                f"{len(m)} voxels",
                timed(lambda: NdtVoxelMap.build(target, 1.0), args.repeats),
            )
        )
        pts = source[rng.choice(len(source), SCAN_POINTS, replace=False)]
        poses = particles_around(ref, rng)
        for nb in (1, 7):
            rows.append(
                (
                    f"score + grad + Hessian, {SCAN_POINTS} pts, {nb} voxel",
                    "ndt_omp pair",
                    timed(lambda n=nb: score_derivatives(m, pts, ref, neighbours=n), args.repeats),
                )
            )
        rows += batched_rows(m, pts, poses, "ndt_omp pair", args.repeats)
    else:
        print(f"(real data skipped: {DATA} not found)")

    print(f"numpy {np.__version__}, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print("| measure | data | median ms | p95 ms | CPU ms |")
    print("| --- | --- | ---: | ---: | ---: |")
    for name, data, (med, p95, cpu) in rows:
        print(f"| {name} | {data} | {med:.1f} | {p95:.1f} | {cpu:.1f} |")


if __name__ == "__main__":
    main()

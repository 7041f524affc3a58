"""ndt3d update time: one `add_point_cloud` that updates the filter (crop, downsample, draw, deskew, motion, NDT
score of every particle on the ground grid, resample, estimate), on the synthetic world of tests/ndt3d_world.py.

Run on demand: `OPENBLAS_NUM_THREADS=1 python benchmarks/ndt3d.py [--repeats 30]`. Prints median / p95 wall time
of the call, the update_ms the localizer reports (the same minus TF lookups and the estimate's drawables), median
CPU time, and the NDT score of the update's own points and particles, timed inside the update (wall and CPU).
Targets at 500 particles x 2000 points (numba path): <= 50 ms, issue 22 <= 15 ms.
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
sys.path.insert(0, str(ROOT / "tests"))

from ndt3d_world import drifting_odometry, lidar_sweep, mount_transform, sample_map, trajectory, world  # noqa: E402

from prism_loc import params as P  # noqa: E402
from prism_loc.ndt3d import Ndt3dLocalizer, Ndt3dParams  # noqa: E402


def run(label: str, params: Ndt3dParams, world_map: np.ndarray, repeats: int) -> list[str]:
    loc = Ndt3dLocalizer(params, world_map, seed=0)
    loc.add_transform(mount_transform(), static=True)
    loc.set_initial_pose(None, trajectory(np.array([0.1]))[0], np.diag([0.1**2, 0.1**2, 0.05**2]))
    rng = np.random.default_rng(1)
    polys = world()
    times = np.arange(0.0, 0.1 * (repeats + 3), 0.02)
    odometry = drifting_odometry(times, rng)
    clouds = [lidar_sweep(0.1 * (k + 1), rng, polys).cloud for k in range(repeats + 1)]
    wall, cpu, reported, score_ms, score_cpu, points = [], [], [], [], [], 0
    scores = loc._sensor.scores
    timed: list[tuple[float, float]] = []

    def timed_scores(*args):  # the update's own call: its points (base frame), particles and ground
        s0, sc0 = time.perf_counter(), time.process_time()
        out = scores(*args)
        timed.append(((time.perf_counter() - s0) * 1e3, (time.process_time() - sc0) * 1e3))
        return out

    loc._sensor.scores = timed_scores
    k = 0
    for i, cloud in enumerate(clouds):
        while k < len(odometry) and odometry[k].stamp <= cloud.stamp + 1e-9:
            loc.add_odometry(odometry[k])
            k += 1
        timed.clear()
        t0, c0 = time.perf_counter(), time.process_time()
        result = loc.add_point_cloud(cloud)
        t1, c1 = time.perf_counter(), time.process_time()
        if result is None or i == 0:  # the first call loads (or compiles) the numba kernel
            continue
        wall.append((t1 - t0) * 1e3)
        cpu.append((c1 - c0) * 1e3)
        reported.append(result.update_ms)
        points = int(loc.state().diagnostics["points_used"])
        score_ms.append(timed[0][0])
        score_cpu.append(timed[0][1])
    n_particles = len(loc.state().particles)
    rows = [
        f"| {label}: add_point_cloud, {n_particles} particles x {points} points | {np.median(wall):.1f} | "
        f"{np.percentile(wall, 95):.1f} | {np.median(cpu):.1f} | {np.median(reported):.1f} |",
        f"| {label}: NDT score in the update | {np.median(score_ms):.1f} | {np.percentile(score_ms, 95):.1f} | "
        f"{np.median(score_cpu):.1f} | |",
    ]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    world_map = sample_map(100.0, np.random.default_rng(1))
    base = Ndt3dParams()
    big = P.replace(base, min_particles=500, max_particles=500, scan_points=2000, scan_leaf_size=0.1, update_min_d=0.0)
    default = P.replace(base, update_min_d=0.0)
    print(
        f"map {len(world_map)} points; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
        f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')}; load average "
        + " / ".join(f"{x:.1f}" for x in os.getloadavg())
    )
    print("| measure | median ms | p95 ms | CPU ms | update_ms |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for row in run("500 x 2000", big, world_map, args.repeats) + run("defaults", default, world_map, args.repeats):
        print(row)


if __name__ == "__main__":
    main()

"""Update time of Laser2dLocalizer (motion + sensor + resample) against particle and beam counts.

Run on demand: `python benchmarks/laser2d.py [--repeats 30] [--model likelihood_field] [--numpy]`. Prints a table of
the median and p95 of `UpdateResult.update_ms` for 100 .. 20000 particles at 60 beams and at all 720 beams, and the
largest particle count that still updates at 10 Hz (median under 100 ms, searched in steps of x1.5). The particle
count is pinned (min_particles = max_particles) so KLD sampling does not change it between updates. With numba
installed the likelihood-field models run its fused kernels; `--numpy` forces the numpy reference (the code before
numba; KLD binning uses numba either way, with the same integers).

The world: a 30 m x 20 m map at 0.05 m with walls and boxes, a 720-beam scan ray cast from the true pose, the
particles spread 0.5 m / 0.26 rad around it, and the robot driving 0.4 m between scans so every scan passes
nav2's per-axis 0.25 m gate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prism_loc.geometry import compose, quaternion_from_yaw  # noqa: E402
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams  # noqa: E402
from prism_loc.laser2d.beam_model import RayCaster  # noqa: E402
from prism_loc.laser2d.likelihood_field import numba_kernels, use_numba  # noqa: E402
from prism_loc.maps.occupancy import OccupancyGrid  # noqa: E402
from prism_loc.messages import LaserScan, Odometry, Transform  # noqa: E402

PARTICLES = (100, 500, 1000, 2000, 5000, 20000)
BEAMS = (60, 720)
RATE_BUDGET_MS = 100.0  # 10 Hz


def benchmark_world(seed: int = 0) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    res, h, w = 0.05, 400, 600
    data = np.zeros((h, w), dtype=np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    for _ in range(40):  # boxes
        r, c = rng.integers(10, h - 30), rng.integers(10, w - 30)
        data[r : r + rng.integers(4, 25), c : c + rng.integers(4, 25)] = 100
    data[200, 50:550] = 100
    data[200, 280:320] = 0  # a door in the long wall
    return OccupancyGrid(data, res, np.array([0.0, 0.0, 0.0]))


def make_scan(caster: RayCaster, pose: np.ndarray, stamp: float, beams: int = 720) -> LaserScan:
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    ranges = caster.cast(pose[None], angles, 12.0)[0].astype(np.float32)
    inc = 2 * np.pi / beams
    return LaserScan(stamp, "laser", -np.pi, np.pi - inc, inc, 0.0, 0.1, 0.05, 12.0, ranges, np.zeros(0, np.float32))


def time_updates(grid: OccupancyGrid, particles: int, beams: int, repeats: int, model: str) -> np.ndarray:
    params = Laser2dParams(
        max_particles=particles, min_particles=particles, max_beams=beams, laser_model_type=model, base_frame_id="base"
    )
    loc = Laser2dLocalizer(params, grid, seed=0)
    loc.add_transform(Transform(0.0, "base", "laser", np.zeros(3), quaternion_from_yaw(0.0)), True)
    caster = RayCaster(grid)
    pose = np.array([5.0, 5.0, 0.0])
    times = []
    for k in range(repeats + 1):
        stamp = 0.1 * k
        loc.add_odometry(
            Odometry(stamp, "odom", "base", np.array([*pose[:2], 0.0]), quaternion_from_yaw(pose[2]), *_zeros())
        )
        if k == 0:
            loc.set_initial_pose(stamp, pose, np.diag([0.25, 0.25, 0.068]))
        result = loc.add_scan(make_scan(caster, pose, stamp))
        if k > 0 and result is not None:  # the first update has no motion step
            times.append(result.update_ms)
        pose = compose(pose, np.array([0.4, 0.0, 0.05]))
    return np.array(times)


def _zeros():
    return np.zeros((6, 6)), np.zeros(3), np.zeros(3), np.zeros((6, 6))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--model", default="likelihood_field_prob")
    parser.add_argument("--particles", type=int, nargs="*", default=list(PARTICLES))
    parser.add_argument("--beams", type=int, nargs="*", default=list(BEAMS))
    parser.add_argument("--numpy", action="store_true", help="force the numpy sensor model (no numba kernels)")
    parser.add_argument("--no-search", action="store_true", help="skip the search for the 10 Hz particle count")
    args = parser.parse_args()
    use_numba(not args.numpy)
    grid = benchmark_world()
    backend = "numba" if numba_kernels() is not None and args.model != "beam" else "numpy"
    print(
        f"laser_model_type={args.model} ({backend}), {args.repeats} updates each; "
        "update_ms = motion + sensor + resample"
    )
    print(f"{'particles':>9} {'beams':>5} {'median ms':>10} {'p95 ms':>8}")
    best_at_10hz = {b: 0 for b in args.beams}
    for beams in args.beams:
        for n in args.particles:
            t = time_updates(grid, n, beams, args.repeats, args.model)
            med, p95 = np.median(t), np.percentile(t, 95)
            print(f"{n:>9} {beams:>5} {med:>10.2f} {p95:>8.2f}", flush=True)
            if med < RATE_BUDGET_MS:
                best_at_10hz[beams] = max(best_at_10hz[beams], n)
    for beams in [] if args.no_search else args.beams:
        # Grow the count by half until the median update no longer fits 100 ms.
        n = best_at_10hz[beams]
        while n > 0:
            candidate = int(n * 1.5)
            if np.median(time_updates(grid, candidate, beams, 5, args.model)) >= RATE_BUDGET_MS:
                break
            n = candidate
        print(f"10 Hz (median update < {RATE_BUDGET_MS:g} ms) at {beams} beams: up to about {n} particles")


if __name__ == "__main__":
    main()

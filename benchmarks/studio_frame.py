"""Server-side cost of drawing one studio frame, and the replay rate reached with drawing on.

    python benchmarks/studio_frame.py [--log LOG --map MAP] [--particles 5000] [--repeats 40]

Prints a table. Targets (issue 4): drawing a frame costs less than one filter update at 2000 particles,
and the 10 Hz sample replays at >= 10x real time with drawing on ("as fast as possible", no browser
attached: the scene messages are still built and queued, which is the server's share of the work).
Issue 9: a frame with 20,000 NDT voxels and a scored 30k-point scan, all new, draws in less than 50 ms.
Uses the bundled sample (maps/sample) when present, else generates a 30 s world into a temp folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.studio.frame import Frame  # noqa: E402
from app.studio.server import SAMPLE_LOG, SAMPLE_MAP  # noqa: E402
from app.studio.studio import Source, Studio  # noqa: E402
from prism_loc.backend import EstimatorState  # noqa: E402
from prism_loc.maps.load import load_map  # noqa: E402
from prism_loc.params import replace  # noqa: E402
from prism_loc.replay.session import Session  # noqa: E402


def world_paths(args: argparse.Namespace) -> tuple[str, str]:
    if args.log:
        return args.log, args.map
    if SAMPLE_LOG.exists():
        return str(SAMPLE_LOG), str(SAMPLE_MAP)
    from prism_loc.sim.simulate import simulate2d

    world = simulate2d(tempfile.mkdtemp(prefix="studio-bench-"), seed=0, duration=30.0)
    return str(world.log_path), str(world.map_yaml)


def synthetic_frame(grid, n_particles: int, n_beams: int, rng: np.random.Generator) -> Frame:
    """A frame like a tracking filter's: particles around a pose, a full scan, 600 updates of history."""
    centre = np.array([*(grid.origin[:2] + np.array(grid.extent) / 2), 0.3])
    particles = centre + rng.normal(0.0, [0.3, 0.3, 0.1], (n_particles, 3))
    weights = rng.random(n_particles)
    angles = np.linspace(-math.pi, math.pi, n_beams, endpoint=False)
    scan = centre[:2] + 4.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    k = 600
    t = np.arange(k) * 0.1
    path = np.column_stack([t, centre[0] + np.cos(t / 10), centre[1] + np.sin(t / 10), t / 10])
    history = {"t": t, "x": path[:, 1], "y": path[:, 2], "yaw": path[:, 3]}
    history |= {"particle_count": np.full(k, n_particles), "ess": np.full(k, n_particles / 2), "update_ms": np.ones(k)}
    state = EstimatorState(
        stamp=60.0, initialized=True, pose=centre, covariance=np.diag([0.04, 0.03, 0.01]), particles=particles,
        weights=weights / weights.sum(), scan_points=scan, level="OK", message="tracking",
        diagnostics={"ess": n_particles / 2, "particle_count": n_particles, "update_ms": 1.0},
    )  # fmt: skip
    return Frame(time=60.0, start=0.0, end=60.0, grid=grid, state=state, estimate_path=path, odometry_path=path,
                 reference_path=path, history=history)  # fmt: skip


def frames_3d(base: Frame, n_voxels: int, n_points: int, count: int, rng: np.random.Generator) -> list[Frame]:
    """Frames of a 3D backend: `n_voxels` NDT-like ellipsoids and a scored `n_points` scan, all new every frame
    (the worst case: every frame redraws both)."""
    centre = np.array([*base.state.pose[:2], 0.0])
    frames = []
    for _ in range(count):
        a = rng.normal(scale=0.15, size=(n_voxels, 3, 3))
        ellipsoids = {
            "means": centre + rng.uniform(-40.0, 40.0, (n_voxels, 3)) * [1.0, 1.0, 0.1],
            "covariances": a @ np.swapaxes(a, 1, 2),
            "values": rng.random(n_voxels),
        }
        cloud = {"points": centre + rng.uniform(-30.0, 30.0, (n_points, 3)), "values": rng.random(n_points)}
        state = dataclasses.replace(base.state, drawables={"ellipsoids": ellipsoids, "cloud": cloud})
        frames.append(dataclasses.replace(base, state=state))
    return frames


def time_ellipsoids_uncapped(server, frames: list[Frame]) -> list[float]:
    """The ellipsoid layer alone with the nearest-N cap lifted: every voxel of the frame drawn."""
    from app.studio import cloud_layers

    class Uncapped(cloud_layers.EllipsoidLayer):
        key = "ellipsoids_uncapped"  # its own scene node, so the studio's layer keeps its own

    layer, cap = Uncapped(server), cloud_layers.MAX_ELLIPSOIDS
    layer.visible, cloud_layers.MAX_ELLIPSOIDS = True, 10**9
    times = []
    try:
        for frame in frames:
            t0 = time.perf_counter()
            with server.atomic():
                layer.update(frame)
            times.append(1e3 * (time.perf_counter() - t0))
    finally:
        cloud_layers.MAX_ELLIPSOIDS = cap
    return times


def time_draws(studio: Studio, frames: list[Frame], repeats: int) -> list[float]:
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        studio._draw(frames[i % len(frames)])
        times.append(1e3 * (time.perf_counter() - t0))
    return times


def filter_update_ms(log: str, grid, particles: int) -> float:
    """Median filter update time with the particle count pinned (min = max) over the first 20 s."""
    session = Session(log, grid=grid)
    session.restart(params=replace(session.params, min_particles=particles, max_particles=particles))
    session.run_until(session.start + 20.0)
    return statistics.median(session.update_arrays().update_ms)


def replay_rate(studio: Studio) -> tuple[float, float, int, int]:
    """Play the whole log as fast as possible with the renderer drawing: (log s / wall s, wall s, frames drawn, skipped)."""
    studio.controller.call(lambda s: s.seek(s.start))
    duration = studio.controller.call(lambda s: s.duration)
    drawn0 = studio.renderer.drawn
    studio.controller.speed = math.inf
    t0 = time.perf_counter()
    studio.controller.playing = True
    while studio.controller.playing:
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    return duration / wall, wall, studio.renderer.drawn - drawn0, studio.renderer.skipped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log")
    parser.add_argument("--map")
    parser.add_argument("--particles", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args()
    import viser

    log, map_path = world_paths(args)
    grid = load_map(map_path)
    server = viser.ViserServer(host="127.0.0.1", port=18700, verbose=False)
    studio = Studio(server, Source(log_path=log, map_path=map_path)).start()
    studio.open(studio.source).result(120)
    rng = np.random.default_rng(0)
    same = [synthetic_frame(grid, args.particles, 720, rng) for _ in range(2)]
    studio._draw(same[0])  # map texture and first meshes: one-off costs, not per frame
    update_path = time_draws(studio, same, args.repeats)
    varying = [synthetic_frame(grid, args.particles + (i % 2) * 7, 720, rng) for i in range(2)]
    recreate_path = time_draws(studio, varying, args.repeats)
    grid_frame = dataclasses.replace(same[0], grid=None)
    studio._draw(grid_frame)
    t0 = time.perf_counter()
    studio._draw(same[0])
    map_ms = 1e3 * (time.perf_counter() - t0)
    voxel_frames = frames_3d(same[0], 20_000, 30_000, 8, rng)
    for layer in studio.layers:
        if layer.key == "ellipsoids":
            layer.visible = True  # off by default
    draw_3d = time_draws(studio, voxel_frames, args.repeats)
    uncapped = time_ellipsoids_uncapped(server, voxel_frames)
    capture = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        studio.controller.call(lambda s: studio._capture(s, studio.controller))
        capture.append(1e3 * (time.perf_counter() - t0))
    filter_2000 = filter_update_ms(log, grid, 2000)
    rate, wall, drawn, skipped = replay_rate(studio)
    studio.close()
    server.stop()

    def row(name: str, value: str, target: str = "") -> None:
        print(f"| {name:<70} | {value:>14} | {target:<26} |")

    print(f"\nlog {log}\nmap {map_path} ({grid.width} x {grid.height} cells)\n")
    print(f"| {'measure':<70} | {'value':>14} | {'target':<26} |\n|{'-' * 72}|{'-' * 16}|{'-' * 28}|")
    med = statistics.median
    row(f"frame draw, {args.particles} particles + 720-beam scan (same N), median", f"{med(update_path):.2f} ms",
        f"< filter @2000 = {filter_2000:.2f} ms")  # fmt: skip
    row("frame draw, particle count changing every frame, median", f"{med(recreate_path):.2f} ms")
    row("frame draw after a new map (texture encode), once", f"{map_ms:.1f} ms")
    row("frame draw + 20k voxels (3000 nearest) + 30k scored pts, new, median", f"{med(draw_3d):.2f} ms",
        "< 50 ms")  # fmt: skip
    row("  ellipsoid layer alone, all 20,000 voxels drawn, median", f"{med(uncapped):.2f} ms", "< 50 ms")
    row("frame capture on the replay thread (state copy + histories), median", f"{med(capture):.2f} ms")
    row("filter update at 2000 particles (laser2d, median over 20 s)", f"{filter_2000:.2f} ms")
    row("replay rate with drawing on, as fast as possible", f"{rate:.1f}x", ">= 10x")
    row("  wall time / frames drawn / frames skipped", f"{wall:.1f} s / {drawn} / {skipped}")
    ok = med(update_path) < filter_2000 and rate >= 10.0 and med(draw_3d) < 50.0 and med(uncapped) < 50.0
    print(f"\n{'targets met' if ok else 'TARGETS MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

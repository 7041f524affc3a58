"""3D global localization (issue 21): the matrix worlds started with no pose, the real handheld scans, the search's
time on a 100 m x 100 m map, and FPFH + RANSAC (open3d) beside it on the same scans.

Run on demand: `python benchmarks/global3d.py [--matrix [--backend B]] [--seeds 0 1 2] [--balm] [--large [--profile]]
[--fpfh N]`
(no option: all but FPFH). Run it with NUMBA_NUM_THREADS=1 on the shared 2-core machine: the NDT kernel's threads
cost 5-10x more than they give at a load of 10 (measured: one 400-point registration 2.1 s with 2 threads, 0.2 s
with one).

- matrix: every world of `tests/matrix3d_worlds.py` replayed by ndt3d (or `--backend lidar3d`) with
  `global_localization=True` (no /initialpose, no GNSS: neither reads it), as `evaluate --global`; `--backend
  fusion3d` replays the same worlds simulated with an outage over the whole drive (no fix at all). A commit is
  right within 0.3 m / 0.05 rad of the truth at its stamp (issue 21); "motion s" is the commit's stamp less the
  first truth motion (> 5 cm).
- balm: each of the 24 handheld scans of `../shared/data/balm-handheld-os0` searched alone over its map; a hit is
  a candidate within 0.5 m / 5 deg of the FAST-LIO2 reference, "rank" the first hit's (issue 21: >= 90 % in the top 5).
- large: one scan of each matrix world searched over its own 40 m x 32 m map and over the nine maps, each cut to 33
  m x 32 m, tiled 3 x 3 into 100 m x 100 m: wall and CPU s of the whole search, of the 2D search alone, its nodes
  (issue 21: <= 1 s on 100 m x 100 m), and whether rank 0 is right.
- fpfh N: FPFH features + RANSAC (open3d's pipelines.registration, hdl_global_localization's other front end) on N
  scans of three matrix worlds and of BALM, 0.4 m voxels as last session's probe; right as above.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from matrix3d_worlds import DATUM, WORLDS  # noqa: E402

from prism_loc.geometry import quaternion_to_matrix  # noqa: E402
from prism_loc.global3d.params import Relocalization3dParams  # noqa: E402
from prism_loc.global3d.search import GlobalSearch3d  # noqa: E402
from prism_loc.io.log_reader import open_log  # noqa: E402
from prism_loc.maps.pcd import read_pcd  # noqa: E402
from prism_loc.ndt import NdtVoxelMap  # noqa: E402
from prism_loc.ndt3d.ground import GroundGrid  # noqa: E402

CACHE = Path("/tmp/prism_loc_global3d_worlds")  # the matrix worlds, built once (~10 s each)
BALM = ROOT.parent / "shared" / "data" / "balm-handheld-os0"
RIGHT_M, RIGHT_RAD = 0.3, 0.05  # issue 21, simulated worlds
BALM_M, BALM_RAD = 0.5, np.deg2rad(5.0)  # issue 21, the handheld scans
TILE_X, TILE_Y = 100.0 / 3.0, 34.0  # m, the 100 m x 100 m tiling's step (each matrix map is 40 m x 32 m)


def world(name: str, gnss: bool = True):
    """The matrix world, simulated once into CACHE; `gnss=False`: the same with an outage over the whole drive
    (fusion3d reads every fix it is given, so "no GNSS" is a log without one, as tests/test_global3d.py's)."""
    from prism_loc.sim3d.simulate import simulate3d

    out = CACHE / (name if gnss else f"{name}_no_gnss")
    if not (out / "world.pkl").exists():
        out.mkdir(parents=True, exist_ok=True)
        kwargs = WORLDS[name].kwargs()
        if not gnss:
            kwargs.update(gnss_outage=(0.0, kwargs["duration"] + 1.0), gnss_jump=None)
        (out / "world.pkl").write_bytes(pickle.dumps(simulate3d(out, **kwargs)))
    return pickle.loads((out / "world.pkl").read_bytes())


def yaw_error(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def base_scan(w, cloud) -> tuple[np.ndarray, np.ndarray]:
    """The cloud in base_link with the true mount (the TF a backend reads), and the lidar's origin there."""
    base_p, base_r = w.pose_at(np.array([cloud.stamp]))
    lidar_p, lidar_r = w.frame_pose_at("lidar", np.array([cloud.stamp]))
    mount_r, mount_t = base_r[0].T @ lidar_r[0], base_r[0].T @ (lidar_p[0] - base_p[0])
    return cloud.xyz.astype(float) @ mount_r.T + mount_t, mount_t


def truth_planar(w, stamp: float) -> np.ndarray:
    p, r = w.pose_at(np.array([stamp]))
    return np.array([p[0, 0], p[0, 1], np.arctan2(r[0, 1, 0], r[0, 0, 0])])


def matrix(seeds: list[int], backend: str = "ndt3d") -> None:
    from prism_loc.evaluation.session_metrics import session_metrics
    from prism_loc.replay.open_session import open_session

    print(f"{'world':<16} {'seed':>4} {'state':<10} {'right':>5} {'motion s':>8} {'err m':>6} {'err rad':>7} "
          f"{'used':>4} {'skip':>4} {'search s':>8} {'cpu s':>6} {'after m':>7}")  # fmt: skip
    rows = []
    for name in WORLDS:
        w = world(name, gnss=backend != "fusion3d")
        stamps = [m.msg.stamp for m in open_log(w.log_path).messages(["/ground_truth"])]
        positions = w.pose_at(np.array(stamps))[0]
        moved = np.flatnonzero(np.linalg.norm(positions - positions[0], axis=1) > 0.05)
        motion_start = stamps[moved[0]] if len(moved) else stamps[0]
        for seed in seeds:
            begin = time.process_time()
            session = open_session(w.log_path, map_path=w.map_path, backend=backend, seed=seed,
                                   global_localization=True, overrides=DATUM if backend == "fusion3d" else ())  # fmt: skip
            session.run_to_end()
            metrics = session_metrics(session, settle_time=1.0)
            r = metrics["relocalization"]
            cpu = time.process_time() - begin
            committed = r["state"] == "committed"
            err_m = err_rad = float("nan")
            motion = float("nan")
            if committed:
                truth = truth_planar(w, r["commit_stamp"])
                err_m = float(np.hypot(*(np.array(r["committed_pose"][:2]) - truth[:2])))
                err_rad = yaw_error(r["committed_pose"][2], truth[2])
                motion = r["commit_stamp"] - motion_start
            right = committed and err_m < RIGHT_M and err_rad < RIGHT_RAD and motion <= 10.0
            after = (metrics["translation_error_m"].get("after_settle") or {}).get("max", float("nan"))
            rows.append((committed and not (err_m < RIGHT_M and err_rad < RIGHT_RAD), right))
            print(f"{name:<16} {seed:>4} {r['state']:<10} {str(right):>5} {motion:>8.1f} {err_m:>6.3f} {err_rad:>7.4f} "
                  f"{r['scans_used']:>4} {r['scans_skipped']:>4} {r['search_time_s']:>8.2f} {cpu:>6.1f} "
                  f"{after:>7.3f}", flush=True)  # fmt: skip
    right = sum(ok for _, ok in rows)
    wrong = sum(bad for bad, _ in rows)  # committed off the truth; a right pose after 10 s is late, not wrong
    print(
        f"right commits within 10 s of motion: {right} of {len(rows)} ({100 * right / len(rows):.0f} %); wrong: {wrong}"
        " (the state is the last search's: a loss and a new search replace an earlier commit)"
    )


def balm() -> None:
    from prism_loc.evaluation.tum import read_tum

    points = read_pcd(BALM / "map.pcd").xyz.astype(float)
    begin = time.perf_counter()
    search = GlobalSearch3d(
        Relocalization3dParams(), points, GroundGrid.build(points, 0.5), NdtVoxelMap.build(points, 1.0)
    )
    print(f"BALM map: {len(points):,} points, projection {search.grid.width} x {search.grid.height} cells, "
          f"built in {time.perf_counter() - begin:.1f} s")  # fmt: skip
    ref = read_tum(BALM / "reference.tum")
    clouds = [m.msg for m in open_log(BALM / "scans.mcap").messages(["/points"])]
    rng = np.random.default_rng(0)
    print(f"{'scan':>4} {'rank':>4} {'K':>3} {'tilt deg':>8} {'err m':>6} {'err deg':>7} {'fit':>5} {'2nd fit':>7} "
          f"{'bbs s':>6} {'total s':>7}")  # fmt: skip
    ranks = []
    for i, cloud in enumerate(clouds):
        xyz = cloud.xyz.astype(float)
        found = search.search(xyz[np.isfinite(xyz).all(axis=1)], np.zeros(3), rng)
        truth_r = quaternion_to_matrix(ref.quaternions[i])
        err_m = np.linalg.norm(found.transforms[:, :3, 3] - ref.positions[i], axis=1)
        traces = np.einsum("ij,kij->k", truth_r, found.transforms[:, :3, :3])
        err_rad = np.arccos(np.clip((traces - 1.0) / 2.0, -1.0, 1.0))
        hit = (err_m < BALM_M) & (err_rad < BALM_RAD)
        rank = int(np.argmax(hit)) if hit.any() else -1
        ranks.append(rank)
        second = found.fits[1] if len(found.fits) > 1 else float("nan")
        k = max(rank, 0)
        print(f"{i:>4} {rank:>4} {len(hit):>3} {np.degrees(found.levelling.tilt):>8.1f} {err_m[k]:>6.3f} "
              f"{np.degrees(err_rad[k]):>7.2f} {found.fits[0]:>5.2f} {second:>7.2f} {found.match.search_time_s:>6.2f} "
              f"{found.search_time_s:>7.2f}", flush=True)  # fmt: skip
    ranks = np.array(ranks)
    top5 = np.count_nonzero((ranks >= 0) & (ranks < 5))
    print(f"true pose in the top 5: {top5} of {len(ranks)} ({100 * top5 / len(ranks):.0f} %); at rank 0: "
          f"{np.count_nonzero(ranks == 0)}")  # fmt: skip


def tiled_map(names: list[str]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The matrix maps (40 m x 32 m each) cut to |x| < 16.7 m and tiled 3 x 3 at 33.3 m x 34 m: 100 m x 100 m."""
    tiles, offsets = [], []
    for k, name in enumerate(names):
        offset = np.array([TILE_X * (k % 3), TILE_Y * (k // 3), 0.0])
        xyz = read_pcd(world(name).map_path).xyz.astype(float)
        tiles.append(xyz[np.abs(xyz[:, 0]) < TILE_X / 2] + offset)
        offsets.append(offset)
    return np.vstack(tiles), offsets


def large(profile: bool = False) -> None:
    """One scan (the 50th) of each matrix world searched over its own 40 m x 32 m map and over the 100 m x 100 m
    tiling: the whole search's wall and CPU time (levelling, projection, branch and bound, NDT refinement).
    `profile`: cProfile over the 100 m x 100 m searches, its top entries by cumulative time printed at the end
    (where the time goes: the tree's bounds, its node bookkeeping, the NDT refinement, levelling and projection)."""
    import cProfile
    import pstats

    profiler = cProfile.Profile() if profile else None
    names = list(WORLDS)
    print(f"{'map':<11} {'scan':<16} {'right':>5} {'err m':>6} {'wall s':>6} {'cpu s':>6} {'bbs s':>6} {'nodes':>9} "
          f"{'yaws':>5}")  # fmt: skip
    tiled, offsets = tiled_map(names)
    maps = [(name, "40 x 32", read_pcd(world(name).map_path).xyz.astype(float), np.zeros(3)) for name in names]
    maps += [(name, "100 x 100", tiled, offset) for name, offset in zip(names, offsets, strict=True)]
    built: dict[int, GlobalSearch3d] = {}
    summary: dict[str, list] = {}
    for name, label, points, offset in maps:
        if id(points) not in built:
            begin = time.perf_counter()
            built.clear()
            built[id(points)] = GlobalSearch3d(
                Relocalization3dParams(), points, GroundGrid.build(points, 0.5), NdtVoxelMap.build(points, 1.0)
            )
            if label != "40 x 32":
                grid = built[id(points)].grid
                print(f"{label} m map: {len(points):,} points, {grid.width} x {grid.height} cells, built in "
                      f"{time.perf_counter() - begin:.1f} s")  # fmt: skip
        search = built[id(points)]
        w = world(name)
        cloud = next(m.msg for i, m in enumerate(open_log(w.log_path).messages(["/points"])) if i == 50)
        scan, sensor = base_scan(w, cloud)
        timed = profiler is not None and label == "100 x 100"
        wall, cpu = time.perf_counter(), time.process_time()
        if timed:
            profiler.enable()
        found = search.search(scan, sensor, np.random.default_rng(0))
        if timed:
            profiler.disable()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        truth = truth_planar(w, cloud.stamp) + [offset[0], offset[1], 0.0]
        best = found.planar[0]
        err = float(np.hypot(*(best[:2] - truth[:2])))
        right = err < RIGHT_M and yaw_error(best[2], truth[2]) < RIGHT_RAD
        summary.setdefault(label, []).append((wall, cpu, found.match.nodes_evaluated, right))
        print(f"{label:<11} {name:<16} {str(right):>5} {err:>6.3f} {wall:>6.2f} {cpu:>6.2f} "
              f"{found.match.search_time_s:>6.2f} {found.match.nodes_evaluated:>9,} {found.match.yaw_count:>5}",
              flush=True)  # fmt: skip
    for label, rows in summary.items():
        wall, cpu, nodes, right = (np.array(c) for c in zip(*rows, strict=True))
        print(f"{label} m: wall median {np.median(wall):.2f} max {wall.max():.2f} s, CPU median {np.median(cpu):.2f} "
              f"max {cpu.max():.2f} s, nodes median {np.median(nodes) / 1e6:.2f} M, right at rank 0 {right.sum()} of "
              f"{len(right)}")  # fmt: skip
    if profiler is not None:
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(16)


def fpfh_ransac(source: np.ndarray, target_down, target_fpfh, voxel: float):
    """open3d's FPFH + RANSAC global registration (Rusu et al. 2009; open3d's global registration tutorial)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source)).voxel_down_sample(voxel)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    fpfh = reg.compute_fpfh_feature(cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
    result = reg.registration_ransac_based_on_feature_matching(
        cloud, target_down, fpfh, target_fpfh, True, 1.5 * voxel,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(100_000, 0.999),
    )  # fmt: skip
    return np.asarray(result.transformation)


def fpfh(count: int, voxel: float = 0.4) -> None:
    import open3d as o3d

    reg = o3d.pipelines.registration

    def prepared(points):
        down = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        return down, reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))

    print(f"{'data':<16} {'scan':>4} {'right':>5} {'err m':>7} {'err deg':>7} {'s':>6}")
    for name in ("at_rest", "sparse_platform", "rings128_wide"):
        w = world(name)
        target = prepared(read_pcd(w.map_path).xyz.astype(float))
        clouds = [m.msg for m in open_log(w.log_path).messages(["/points"])]
        for i in np.linspace(0, len(clouds) - 1, count).round().astype(int):
            scan, _ = base_scan(w, clouds[i])
            begin = time.perf_counter()
            t = fpfh_ransac(scan, *target, voxel)
            seconds = time.perf_counter() - begin
            truth = truth_planar(w, clouds[i].stamp)
            err = float(np.hypot(*(t[:2, 3] - truth[:2])))
            yaw = yaw_error(np.arctan2(t[1, 0], t[0, 0]), truth[2])
            right = err < RIGHT_M and yaw < RIGHT_RAD
            print(f"{name:<16} {i:>4} {str(right):>5} {err:>7.2f} {np.degrees(yaw):>7.1f} {seconds:>6.1f}", flush=True)
    from prism_loc.evaluation.tum import read_tum

    target = prepared(read_pcd(BALM / "map.pcd").xyz.astype(float))
    ref = read_tum(BALM / "reference.tum")
    clouds = [m.msg for m in open_log(BALM / "scans.mcap").messages(["/points"])]
    for i in np.linspace(0, len(clouds) - 1, count).round().astype(int):
        xyz = clouds[i].xyz.astype(float)
        begin = time.perf_counter()
        t = fpfh_ransac(xyz[np.isfinite(xyz).all(axis=1)], *target, voxel)
        seconds = time.perf_counter() - begin
        err = float(np.linalg.norm(t[:3, 3] - ref.positions[i]))
        rot = quaternion_to_matrix(ref.quaternions[i]).T @ t[:3, :3]
        ang = float(np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1)))
        right = err < BALM_M and ang < BALM_RAD
        print(f"{'balm':<16} {i:>4} {str(right):>5} {err:>7.2f} {np.degrees(ang):>7.1f} {seconds:>6.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--matrix", action="store_true")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--backend", default="ndt3d", choices=("ndt3d", "lidar3d", "fusion3d"), help="of the matrix rows"
    )
    parser.add_argument("--balm", action="store_true")
    parser.add_argument("--large", action="store_true")
    parser.add_argument("--profile", action="store_true", help="with --large: cProfile the 100 m x 100 m searches")
    parser.add_argument("--fpfh", type=int, default=0, help="scans per data set for FPFH + RANSAC (0: none)")
    args = parser.parse_args()
    everything = not (args.matrix or args.balm or args.large or args.fpfh)
    if args.matrix or everything:
        matrix(args.seeds, args.backend)
    if args.balm or everything:
        balm()
    if args.large or everything:
        large(args.profile)
    if args.fpfh:
        fpfh(args.fpfh)


if __name__ == "__main__":
    main()

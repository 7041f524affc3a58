"""NDT registration on the ndt_omp Velodyne pair: ours (numba, numpy) beside PCL's NormalDistributionsTransform.

Run on demand: `python benchmarks/register.py [--runs 10] [--with-pcl]`. Target 251370668.pcd, source
251371071.pcd voxel-downsampled at 0.1 m, from identity, resolution 2.0 m, step 0.1, epsilon 0.01, at most 35
iterations; the error is against small_gicp's T_target_source (beside the scans). Prints a Markdown table: points
after downsampling, iterations, align ms (median of the runs; the map build is timed apart, as PCL's
setInputTarget), error in mm and deg.

--with-pcl builds benchmarks/register_pcl.cpp (needs libpcl-dev: `apt-get install -y libpcl-dev`) with g++ and
pkg-config into --build-dir (default /tmp/prism_loc_register_pcl, outside git) and runs it on the same pair.
PCL 1.12+ stops when the step's squared translation is <= epsilon, so with epsilon 0.01 it stops after its first
0.1 m step; the row "PCL, epsilon 1e-4" uses the squared threshold that means 0.01 m, for a converged comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from prism_loc.cloud.preprocess import voxel_downsample  # noqa: E402
from prism_loc.maps.pcd import read_pcd  # noqa: E402
from prism_loc.ndt.registration import NdtRegistrationParams, register, warm_up  # noqa: E402
from prism_loc.ndt.voxel_map import NdtVoxelMap  # noqa: E402

PAIR = ROOT.parent / "shared" / "data" / "ndt-omp-scans"
TARGET, SOURCE = PAIR / "251370668.pcd", PAIR / "251371071.pcd"
REFERENCE = PAIR / "T_target_source_from_small_gicp.txt"
RESOLUTION, LEAF, STEP, EPSILON, MAX_ITERATIONS = 2.0, 0.1, 0.1, 0.01, 35
NAMES = {27: "radius (PCL's)", 7: "7 voxels", 1: "1 voxel"}


def pose_error(estimate: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(mm, deg) of reference^-1 estimate."""
    d = np.linalg.inv(reference) @ estimate
    cos = np.clip((np.trace(d[:3, :3]) - 1) / 2, -1.0, 1.0)
    return float(np.linalg.norm(d[:3, 3]) * 1e3), math.degrees(math.acos(cos))


def ours() -> list[dict]:
    """One config per row: name, points, build_ms and run() -> (align ms, transform, iterations text)."""
    target = read_pcd(TARGET).xyz.astype(np.float64)
    scan = read_pcd(SOURCE).xyz.astype(np.float64)
    source = scan[voxel_downsample(scan, LEAF)]
    start = time.perf_counter()
    ndt_map = NdtVoxelMap.build(target, RESOLUTION)
    ndt_map.hash_index  # noqa: B018 (built on first use; part of the build)
    build_ms = (time.perf_counter() - start) * 1e3
    configs = []
    mt, bt = "more-thuente", "backtracking"
    for backend, neighbours, search in [("numba", 27, mt), ("numba", 27, bt), ("numba", 7, mt), ("numba", 1, mt),
                                        ("numpy", 27, mt), ("numpy", 7, mt), ("numpy", 1, mt)]:  # fmt: skip
        params = NdtRegistrationParams(step_size=STEP, transformation_epsilon=EPSILON, max_iterations=MAX_ITERATIONS,
                                       neighbours=neighbours, backend=backend, line_search=search)  # fmt: skip
        warm_up(ndt_map, params)

        def run(params=params) -> tuple[float, np.ndarray, str]:
            start = time.perf_counter()
            result = register(ndt_map, source, np.eye(4), params)
            ms = (time.perf_counter() - start) * 1e3
            return ms, result.transform, f"{result.iterations} ({result.evaluations})"

        name = f"ours, {backend}, {NAMES[neighbours]}" + (", backtracking" if search == bt else "")
        configs.append({"name": name, "points": len(source), "build_ms": build_ms, "run": run,
                        "slow": backend == "numpy"})  # fmt: skip
    return configs


def build_pcl(build_dir: Path) -> Path:
    """Compile register_pcl.cpp with g++ against the system PCL (pkg-config); returns the binary."""
    if shutil.which("pkg-config") is None or subprocess.run(["pkg-config", "--exists", "pcl_registration"]).returncode:
        sys.exit("PCL not found: apt-get install -y libpcl-dev (and pkg-config)")
    build_dir.mkdir(parents=True, exist_ok=True)
    binary = build_dir / "register_pcl"
    source = ROOT / "benchmarks" / "register_pcl.cpp"
    if binary.exists() and binary.stat().st_mtime > source.stat().st_mtime:
        return binary
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", "pcl_registration", "pcl_io", "pcl_filters"],
                           check=True, capture_output=True, text=True).stdout.split()  # fmt: skip
    # -O3 -DNDEBUG: CMake's Release flags, as PCL users build
    cmd = ["g++", "-O3", "-DNDEBUG", "-std=c++17", "-w", str(source), "-o", str(binary), *flags]
    print("building:", " ".join(cmd[:7]), "...", file=sys.stderr)
    subprocess.run(cmd, check=True)
    return binary


def pcl_configs(binary: Path) -> list[dict]:
    """PCL at epsilon 0.01 (as asked) and 1e-4 (0.01 m under PCL 1.12+'s squared-translation test); one align per
    process start, so its runs interleave with ours under the same machine load."""
    configs = []
    for epsilon in (EPSILON, 1e-4):
        args = [str(binary), str(TARGET), str(SOURCE), str(RESOLUTION), str(LEAF), str(STEP), str(epsilon),
                str(MAX_ITERATIONS), "1"]  # fmt: skip
        first = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)

        def run(args=args) -> tuple[float, np.ndarray, str]:
            res = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
            transform = np.array(res["transform"], dtype=np.float64).reshape(4, 4)
            return res["align_ms"][0], transform, str(res["iterations"])  # PCL reports no evaluation count

        configs.append({"name": f"PCL {pcl_version()}, epsilon {epsilon:g}", "points": first["points"],
                        "build_ms": first["build_ms"], "run": run, "slow": False})  # fmt: skip
    return configs


def pcl_version() -> str:
    out = subprocess.run(["pkg-config", "--modversion", "pcl_registration"], capture_output=True, text=True)
    return out.stdout.strip()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="rounds (median reported); numpy rows: 3 at most")
    parser.add_argument("--with-pcl", action="store_true", help="build and run PCL's NDT beside ours")
    parser.add_argument("--build-dir", type=Path, default=Path("/tmp/prism_loc_register_pcl"))
    args = parser.parse_args()
    if not PAIR.is_dir():
        sys.exit(f"the ndt_omp pair is not at {PAIR}")
    load_before = os.getloadavg()[0]
    configs = ours() + (pcl_configs(build_pcl(args.build_dir)) if args.with_pcl else [])
    reference = np.loadtxt(REFERENCE)
    times: dict[str, list[float]] = {c["name"]: [] for c in configs}
    last: dict[str, tuple] = {}
    for round_ in range(args.runs):  # round-robin, so every row sees the same load
        for c in configs:
            if c["slow"] and round_ >= 3:
                continue
            ms, transform, iterations = c["run"]()
            times[c["name"]].append(ms)
            last[c["name"]] = (transform, iterations)
    rows = []
    for c in configs:
        transform, iterations = last[c["name"]]
        mm, deg = pose_error(transform, reference)
        rows.append({**c, "iterations": iterations, "align_ms": float(np.median(times[c["name"]])),
                     "runs": len(times[c["name"]]), "mm": mm, "deg": deg})  # fmt: skip
    load_after = os.getloadavg()[0]
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"{stamp}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load_before:.1f} -> {load_after:.1f}; resolution {RESOLUTION} m, leaf {LEAF} m, "
          f"step {STEP}, epsilon {EPSILON}, max {MAX_ITERATIONS} iterations, from identity\n")  # fmt: skip
    print(
        "| implementation | points | iterations (evaluations) | align ms (median) | runs | build ms | error mm | error deg |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['name']} | {r['points']} | {r['iterations']} | {r['align_ms']:.1f} | {r['runs']} | "
              f"{r['build_ms']:.1f} | {r['mm']:.1f} | {r['deg']:.3f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

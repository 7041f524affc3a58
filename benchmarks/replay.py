"""Headless replay speed of every backend (issue 22): log seconds / wall seconds and where the wall time goes.

Run on demand: `python benchmarks/replay.py [--case NAME ...] [--office DIR] [--drive3d DIR] [--repeats 1]
[--profile OUT.prof]`.

Each case opens a Session as `evaluate` does (`open_session`; printed apart: map read, NDT voxel map) and replays it
to the end (`Session.run_to_end`). Columns:
- `numba s`: importing numba and its first kernel call (typing and target set-up, ~0.5 s CPU; each later kernel
  loads from the cache in ~10 ms) in this process before the replay, a one-off per process (`tune` pays it once for
  all its trials, `evaluate` once a run); 0 when an earlier case of the same run paid it;
- `wall s`: the replay, decoding and filter included; `x real`: log seconds / wall seconds; `cpu s` the process
  time of the same (on a machine shared with other jobs the one to compare; numba threads add theirs);
- `filter s`: the sum of the updates' `update_ms` (the filter's own work: motion, sensor model, resampling for
  laser2d; registration and the ESKF / particle update for the 3D backends), and its share of the wall time;
- `filter cpu s` (laser2d): the process time of the same three steps, and its share of `cpu s`: the pipeline
  (reading, decoding, TF, beams, clustering, histories, diagnostics) is `cpu s` - `filter cpu s`;
- `read s`: a second pass of the reader alone over the session's topics (decode + convert to `prism_loc.messages`),
  a part of the pipeline: pipeline = wall - filter.

Cases: `office` is a 190 s `simulate2d --layout office4 --seed 1 --duration 190` drive (made in a temporary folder
unless `--office DIR` names one), `sample2d` the bundled 2D sample, `intel` the Intel Research Lab ROS 1 bag
(`../shared/data/intel-lab-carmen/`, skipped when absent), `ndt3d` and `fusion3d` the bundled 3D sample, `drive3d`
fusion3d on `simulate3d --seed 0` with its defaults (60 s, IMU 200 Hz, 10 Hz lidar of 16 rings x 900 columns, a
0.1 m map: the issue's full-size drive; made in a temporary folder unless `--drive3d DIR` names one, ~65 MB).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from app.commands.evaluate import initial_covariance  # noqa: E402
from prism_loc.replay.open_session import open_session  # noqa: E402

INTEL = ROOT.parent / "shared" / "data" / "intel-lab-carmen"
SAMPLE3D = ROOT / "maps" / "sample3d"
# The log has no /initialpose: its first reference pose (x, y, yaw), at its stamp (intel-lab-carmen/README.md).
INTEL_START = (976052890.244, (0.600, -0.032, -0.355))
DATUM = ("datum_latitude=48.2629", "datum_longitude=11.6681", "datum_altitude=480")  # maps/sample3d/world.yaml


def cases(office: Path, drive3d: Path) -> dict[str, dict]:
    return {
        "office": dict(log=office / "drive.mcap", map_path=office / "map.yaml", backend="laser2d"),
        "sample2d": dict(
            log=ROOT / "maps/sample/drive.mcap", map_path=ROOT / "maps/sample/map.yaml", backend="laser2d"
        ),
        "intel": dict(
            log=INTEL / "intel_raw.bag",
            map_path=INTEL / "maps/intel_corrected_map.yaml",
            backend="laser2d",
            initial_pose=INTEL_START,
        ),
        "ndt3d": dict(log=SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd", backend="ndt3d"),
        "fusion3d": dict(
            log=SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd", backend="fusion3d", overrides=list(DATUM)
        ),
        # simulate3d's datum is the same for every seed (prism_loc/sim3d), so the sample's DATUM fits.
        "drive3d": dict(
            log=drive3d / "drive.mcap", map_path=drive3d / "map.pcd", backend="fusion3d", overrides=list(DATUM)
        ),
    }


def simulate(command: str, folder: Path, *args: str) -> None:
    line = [sys.executable, str(ROOT / "launch.py"), command, "--out", str(folder), *args]
    subprocess.run(line, check=True, stdout=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(ROOT)})


def _time_laser2d_filter(estimator) -> list[float] | None:
    """[CPU s] that grows with the process time spent in laser2d's motion model, sensor model and resampling (what
    its update_ms times, in wall time), by wrapping them on this one estimator; None for other backends. CPU, not
    wall: on this shared machine wall time mostly measures the other jobs. The numba kernels' threads are counted,
    as in the `cpu s` column."""
    if not all(hasattr(estimator, name) for name in ("_motion", "_sensor", "_resample")):
        return None
    total = [0.0]

    def timed(function):
        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                total[0] += time.process_time() - start

        return wrapper

    estimator._motion.sample = timed(estimator._motion.sample)
    estimator._sensor.log_likelihood = timed(estimator._sensor.log_likelihood)
    estimator._resample = timed(estimator._resample)
    return total


def load_numba() -> float:
    """Wall s to import numba and make its first kernel call (the one-off set-up every later kernel shares)."""
    start = time.perf_counter()
    from prism_loc.mcl.kld import occupied_bins

    occupied_bins(np.zeros(1, dtype=np.int64))
    return time.perf_counter() - start


def run_case(name: str, case: dict, profile: str | None) -> dict:
    numba_s = load_numba()
    start = time.perf_counter()
    session = open_session(
        str(case["log"]), map_path=str(case["map_path"]), backend=case["backend"], overrides=case.get("overrides", [])
    )
    session.snapshot_interval = math.inf  # as evaluate and tune run it
    if "initial_pose" in case:
        stamp, pose = case["initial_pose"]
        session.post_initial_pose(np.array(pose), initial_covariance(session.params), stamp)
    filter_cpu = _time_laser2d_filter(session._estimator)
    opened, cpu = time.perf_counter(), time.process_time()
    profiler = cProfile.Profile(time.process_time) if profile else None  # CPU: the machine is shared
    if profiler is not None:
        profiler.enable()
    session.run_to_end()
    if profiler is not None:
        profiler.disable()
        profiler.dump_stats(f"{profile}.{name}")
    wall, cpu = time.perf_counter() - opened, time.process_time() - cpu
    filter_s = sum(u.update_ms for u in session.updates) / 1e3
    topics = sorted(session._inputs.roles)
    read_start = time.perf_counter()
    count = sum(1 for _ in session.reader.messages(topics))
    read_s = time.perf_counter() - read_start
    return dict(
        filter_cpu=filter_cpu[0] if filter_cpu else math.nan,
        case=name,
        numba=numba_s,
        log=session.duration,
        open=opened - start,
        wall=wall,
        cpu=cpu,
        filter=filter_s,
        read=read_s,
        messages=count,
        updates=len(session.updates),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--case", action="append", help="office, sample2d, intel, ndt3d, fusion3d, drive3d (default: all)"
    )
    parser.add_argument("--office", type=Path, help="folder of a simulate2d office drive (default: made here)")
    parser.add_argument("--drive3d", type=Path, help="folder of a simulate3d --seed 0 drive (default: made here)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--profile", help="write a cProfile of each case's replay to PROFILE.<case>")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        office, drive3d = args.office or Path(tmp) / "office", args.drive3d or Path(tmp) / "drive3d"
        chosen = args.case or list(cases(office, drive3d))
        if args.office is None and "office" in chosen:
            simulate("simulate2d", office, "--layout", "office4", "--seed", "1", "--duration", "190")
        if args.drive3d is None and "drive3d" in chosen:
            simulate("simulate3d", drive3d, "--seed", "0")
        table = cases(office, drive3d)
        rows = []
        for name in chosen:
            if name == "intel" and not INTEL.exists():
                print(f"intel: skipped, {INTEL} is absent")
                continue
            for _ in range(args.repeats):
                rows.append(run_case(name, table[name], args.profile))
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min), {os.cpu_count()} cores")
    print(
        "| case | log s | messages | updates | numba s | open s | wall s | x real | cpu s | x real (cpu) | "
        "filter s (share) | filter cpu s (share) | read s (share) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['case']} | {r['log']:.1f} | {r['messages']} | {r['updates']} | {r['numba']:.2f} | {r['open']:.2f} | "
            f"{r['wall']:.2f} | "
            f"{r['log'] / r['wall']:.1f}x | {r['cpu']:.2f} | {r['log'] / r['cpu']:.1f}x | "
            f"{r['filter']:.2f} ({r['filter'] / r['wall']:.0%}) | "
            f"{r['filter_cpu']:.2f} ({r['filter_cpu'] / r['cpu']:.0%}) | "
            f"{r['read']:.2f} ({r['read'] / r['wall']:.0%}) |"
        )


if __name__ == "__main__":
    main()

"""laser2d on the whole of every real log in ../shared/data: our defaults beside nav2's model, one table.

Run on demand: `python benchmarks/laser2d_real_logs.py [--logs neato-ac109-a intel-lab ...] [--set key=value ...]
[--seed N] [--data ../shared/data]`. Each log is replayed from its start pose (prism_loc/evaluation/real_logs.py) with
our defaults (plus `--set`) and with nav2_amcl's `likelihood_field` model and defaults; the table has the position
and yaw error against the log's reference at every scan (mean / max), the position error at the scans the reference
was solved at (`reference_scan_errors`; the Intel Lab's stamps are out of acquisition order), the share of each
scan's endpoints within 0.10 m of a wall (median / p10), the filter updates, and the CPU seconds of the replay (the
Intel Lab's 45 minutes among them). tests/test_laser2d_real_logs.py runs windows of the same comparison in the suite.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from prism_loc import params as P  # noqa: E402
from prism_loc.evaluation.real_logs import REAL_LOGS, nav2_model, run_real_log  # noqa: E402
from prism_loc.laser2d import Laser2dParams  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _cell(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def row(name: str, model: str, summary: dict) -> str:
    s = summary
    error = f"{_cell(s['position_mean_m'])} / {_cell(s['position_max_m'])} m"
    yaw = f"{_cell(s['yaw_mean_rad'])} / {_cell(s['yaw_max_rad'])} rad"
    if s["position_mean_m"] is None:
        error = yaw = "-"
    at_scans = f"{_cell(s['reference_scans_mean_m'])} / {_cell(s['reference_scans_max_m'])} m ({s['reference_scans']})"
    if not s["reference_scans"]:
        at_scans = "-"
    fit = f"{_cell(s['alignment_median'])} / {_cell(s['alignment_p10'])}"
    return f"| {name} | {model} | {error} | {yaw} | {at_scans} | {fit} | {s['updates']} | {s['seconds']:.1f} |"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", nargs="+", default=list(REAL_LOGS), choices=list(REAL_LOGS))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override our defaults")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args()
    ours = P.with_overrides(Laser2dParams(), args.set) if args.set else Laser2dParams()
    print(
        "| log | model | position error mean / max | yaw error mean / max | at the reference's scans (count) "
        "| wall share median / p10 | updates | CPU s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.logs:
        for model, params in (("ours", ours), ("nav2", nav2_model())):
            result = run_real_log(args.data, REAL_LOGS[name], params, seed=args.seed)
            print(row(name, model, result.summary()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

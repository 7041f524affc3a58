"""`compare`: two parameter sets (A, B) on the same log(s) over K seeds, with a paired confidence interval of B - A.

Each (log, seed) is run once with A and once with B, so the runs pair up: the same messages, the same random
stream, only the parameters differ. Per metric, the table gives each set's mean and standard deviation over the
runs and the mean of the per-pair differences B - A with a Student-t interval (n - 1 degrees of freedom, over the
n = logs x seeds pairs; scipy.stats.t). Every metric here is better lower; where the interval excludes zero the
lower side is named better, else "no difference". One pair (one log, one seed) has no interval.

The errors are evaluate's (at every scan, against the reference topic, `compute_metrics`), the time to converge
counts from the filter's seed (the log's /initialpose) as evaluate's does; a run that never converges counts the
rest of the log (a lower bound, flagged in the table), so it weighs as the failure it is instead of dropping out.

Two sets that load equal are run once and shared: their differences are zero by the project's determinism
contract (same seed, log and parameters: the same numbers), and the update-time noise of a second run of the same
configuration would otherwise show up as a "difference".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats
from tqdm import tqdm

from app import arg_types
from app.topic_option import named_topics
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.evaluation.session_metrics import session_metrics
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS
from prism_loc.replay.open_session import open_session
from prism_loc.replay.params_files import backend_params
from prism_loc.replay.topics import ROLES

HELP = "run two parameter sets over K seeds on the same log(s): each metric's mean and spread, B - A with a confidence interval"
DEFAULT_SEEDS = 5
DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True)
class Metric:
    key: str
    label: str
    unit: str
    digits: int


# Every one is better lower.
METRICS = (
    Metric("position_mean_m", "position error mean", "m", 4),
    Metric("position_rmse_m", "position error rmse", "m", 4),
    Metric("position_max_m", "position error max", "m", 4),
    Metric("yaw_mean_rad", "yaw error mean", "rad", 4),
    Metric("yaw_max_rad", "yaw error max", "rad", 4),
    Metric("time_to_converge_s", "time to converge", "s", 2),
    Metric("update_ms_median", "update time median", "ms", 3),
)


def confidence(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a level between 0 and 1 such as 0.95, got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a level between 0 and 1 such as 0.95, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", help="map file (Nav2 map.yaml, or .pcd for a 3D backend); default: the log's /map")
    parser.add_argument("--log", action="append", required=True, help="a log to run on (give several to pool them)")
    parser.add_argument(
        "--params", action="append", default=[], metavar="YAML", help="parameter file: give it twice, A then B"
    )
    parser.add_argument("--backend", default="laser2d", help="estimator backend (default laser2d)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter in both sets"
    )
    parser.add_argument("--reference", help="reference pose topic (default /ground_truth when the log has it)")
    parser.add_argument(
        "--topic", action="append", default=[], metavar="ROLE=TOPIC",
        help=f"name the topic of a role ({', '.join(ROLES)}); default: found by type",
    )  # fmt: skip
    parser.add_argument(
        "--seeds", type=arg_types.positive_count, default=DEFAULT_SEEDS, help="seeds per log (default 5)"
    )
    parser.add_argument("--seed", type=arg_types.seed, default=0, help="the first seed (default 0): seeds N .. N+K-1")
    parser.add_argument(
        "--confidence", type=confidence, default=DEFAULT_CONFIDENCE, help="level of the interval (default 0.95)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object instead of the table")
    arg_types.add_max_map_cells(parser)


def run_metrics(session: Any) -> dict[str, Any]:
    """Replay `session` to its end; the metrics of METRICS (None where the run has none), as evaluate takes them."""
    if session.topics["reference"] is None:
        raise UserError(f"{session.log_path}: no reference topic to compare the sets against (--reference TOPIC)")
    session.run_to_end()
    metrics = session_metrics(session)
    position = (metrics.get("position_error_m") or {}).get("all") or {}
    yaw = (metrics.get("yaw_error_rad") or {}).get("all") or {}
    converge_from = metrics["converge_from"]["stamp"]  # evaluate's: from the seed (the log's start without one)
    converged = metrics.get("converged_at")
    # never converged: the rest of the log, a lower bound of the time it would have taken
    converge = (session.end if converged is None else converged) - converge_from
    return {
        "position_mean_m": position.get("mean"),
        "position_rmse_m": position.get("rmse"),
        "position_max_m": position.get("max"),
        "yaw_mean_rad": yaw.get("mean"),
        "yaw_max_rad": yaw.get("max"),
        "time_to_converge_s": max(0.0, converge) if position else None,
        "update_ms_median": (metrics.get("update_ms") or {}).get("median"),
        "converged": converged is not None,
        "updates": metrics["updates"],
    }


def paired_difference(a: np.ndarray, b: np.ndarray, level: float) -> dict[str, Any]:
    """Mean of the per-pair differences b - a and its Student-t interval at `level` (None with one pair)."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    n = len(d)
    mean = float(np.mean(d))
    if n < 2:
        return {"mean": mean, "std": None, "low": None, "high": None, "n": n}
    std = float(np.std(d, ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "low": mean - half, "high": mean + half, "n": n}


def better_of(difference: dict[str, Any]) -> str | None:
    """ "A" / "B" where the interval of B - A excludes zero (lower is better), "no difference", None: no interval."""
    if difference["low"] is None:
        return None
    if difference["low"] > 0.0:
        return "A"
    if difference["high"] < 0.0:
        return "B"
    return "no difference"


def _spread(values: np.ndarray) -> dict[str, Any]:
    return {
        "mean": float(np.mean(values)),
        "std": float(np.std(values, ddof=1)) if len(values) > 1 else None,
        "values": [float(v) for v in values],
    }


def compare(args: argparse.Namespace) -> dict[str, Any]:
    """Run both sets of `args` over every log and seed; the result as a JSON-ready dict."""
    if len(args.params) != 2:
        raise UserError(f"--params: give it exactly twice, A then B (got {len(args.params)})")
    topics = named_topics(getattr(args, "topic", []))
    if args.reference:
        topics["reference"] = args.reference
    sets = [backend_params(args.backend, path, args.set) for path in args.params]
    identical = sets[0] == sets[1]
    seeds = [args.seed + k for k in range(args.seeds)]
    if seeds[-1] > arg_types.MAX_SEED:
        raise UserError(f"--seed {args.seed} --seeds {args.seeds}: the last seed passes {arg_types.MAX_SEED}")
    runs: list[dict[str, Any]] = []
    reference_topics = set()
    total = len(args.log) * len(seeds) * (1 if identical else 2)
    with tqdm(total=total, desc="compare", unit="run", file=sys.stderr, leave=False) as bar:
        for log in args.log:
            for seed in seeds:
                pair = {}
                for name, params in zip("AB", sets, strict=True):
                    if name == "B" and identical:
                        pair["B"] = pair["A"]
                        continue
                    session = open_session(
                        log, map_path=args.map, backend=args.backend, params=params, seed=seed,
                        topics=dict(topics), max_map_cells=getattr(args, "max_map_cells", DEFAULT_MAX_MAP_CELLS),
                    )  # fmt: skip
                    pair[name] = run_metrics(session)
                    reference_topics.add(session.topics["reference"])
                    bar.update(1)
                runs += [{"log": str(log), "seed": seed, "set": name, "metrics": m} for name, m in pair.items()]
    table = {}
    for metric in METRICS:
        a = [r["metrics"][metric.key] for r in runs if r["set"] == "A"]
        b = [r["metrics"][metric.key] for r in runs if r["set"] == "B"]
        if any(v is None for v in (*a, *b)):
            missing = sum(v is None for v in (*a, *b))
            table[metric.key] = {"label": metric.label, "unit": metric.unit, "missing_runs": missing}
            continue
        difference = paired_difference(np.array(a), np.array(b), args.confidence)
        table[metric.key] = {
            "label": metric.label,
            "unit": metric.unit,
            "a": _spread(np.array(a)),
            "b": _spread(np.array(b)),
            "difference": difference,
            "better": better_of(difference),
        }
    not_converged = {name: sum(not r["metrics"]["converged"] for r in runs if r["set"] == name) for name in ("A", "B")}
    return {
        "backend": args.backend,
        "logs": [str(Path(log).resolve()) for log in args.log],
        "map": None if args.map is None else str(Path(args.map).resolve()),
        "seeds": seeds,
        "reference_topics": sorted(reference_topics),
        "confidence": args.confidence,
        "paired_by": "log and seed",
        "a": {"params": str(Path(args.params[0]).resolve())},
        "b": {"params": str(Path(args.params[1]).resolve())},
        "overrides": list(args.set),
        "identical": identical,
        "b_differs_in": differences(sets[0], sets[1]),
        "not_converged": not_converged,
        "metrics": table,
        "runs": runs,
    }


def differences(a: Any, b: Any) -> dict[str, list[Any]]:
    """name -> [A's value, B's value] for every parameter the two sets disagree on, in spec order."""
    return {
        i.name: [getattr(a, i.name), getattr(b, i.name)] for i in P.spec(a) if getattr(a, i.name) != getattr(b, i.name)
    }


def _number(value: float | None, digits: int, sign: bool = False) -> str:
    if value is None:
        return "n/a"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def table_text(result: dict[str, Any]) -> str:
    """The result as the table the command prints."""
    level = f"{100 * result['confidence']:g}%"
    n_logs, seeds = len(result["logs"]), result["seeds"]
    lines = [
        f"compare: {n_logs} log{'s' if n_logs > 1 else ''} x {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), "
        f"backend {result['backend']}, reference {', '.join(result['reference_topics'])}; "
        f"B - A with its {level} interval, paired by log and seed",
        f"A: {result['a']['params']}",
        f"B: {result['b']['params']}",
    ]
    if result["identical"]:
        lines.append("A and B load equal: each run done once and shared, so every difference is zero")
    else:
        shown = [f"{k} {a!r} -> {b!r}" for k, (a, b) in list(result["b_differs_in"].items())[:8]]
        more = len(result["b_differs_in"]) - len(shown)
        lines.append(f"B differs in: {', '.join(shown)}{f' (+{more} more)' if more > 0 else ''}")
    header = f"{'metric':<28} {'A mean ± sd':>20} {'B mean ± sd':>20} {f'B - A [{level} interval]':>32}  better"
    lines += [header, "-" * len(header)]
    for metric in METRICS:
        row = result["metrics"][metric.key]
        name = f"{metric.label} ({metric.unit})"
        if "missing_runs" in row:
            lines.append(f"{name:<28} n/a: {row['missing_runs']} runs have no value (no filter update?)")
            continue
        d, digits = row["difference"], metric.digits
        a = f"{_number(row['a']['mean'], digits)} ± {_number(row['a']['std'], digits)}"
        b = f"{_number(row['b']['mean'], digits)} ± {_number(row['b']['std'], digits)}"
        interval = (
            "" if d["low"] is None else f" [{_number(d['low'], digits, True)}, {_number(d['high'], digits, True)}]"
        )
        better = row["better"] or "n/a (one run: no interval)"
        lines.append(f"{name:<28} {a:>20} {b:>20} {_number(d['mean'], digits, True) + interval:>32}  {better}")
    failed = {k: v for k, v in result["not_converged"].items() if v}
    if failed:
        counts = ", ".join(f"{k} {v}" for k, v in failed.items())
        lines.append(f"never converged (time to converge counts the rest of the log): {counts} runs")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    result = compare(args)
    print(json.dumps(result) if args.json else table_text(result))
    return 0

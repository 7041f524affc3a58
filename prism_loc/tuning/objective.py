"""What `tune` minimises: one metric of `evaluate`'s metrics.json, averaged over every log and seed, with a failed
run scored as a failure (FAILURE_PENALTY), never dropped, so a set that works on one log and fails on another is
not ranked by its lucky run.

A run fails when it raised a UserError, gave no filter update, did not converge (its position error above the
convergence tolerance at the end, `metrics.converged_at` None), committed a global localization to the wrong
place, or gave no value for the metric. `run_score` and `aggregate` are pure (a metrics dict in, numbers out).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

FAILURE_PENALTY = 1000.0  # in the metric's unit (m, rad, s or ms): far above what any working run scores
ERRORS = {
    "position": "position_error_m",
    "yaw": "yaw_error_rad",
    "translation": "translation_error_m",
    "z": "z_error_m",
    "rotation": "rotation_error_rad",
}
STATS = ("mean", "median", "rmse", "max")
# position_rmse, yaw_max, ...: the error at every scan; *_settled: after the settle time; and the time to converge
METRICS = (
    *(f"{error}_{stat}" for error in ERRORS for stat in STATS),
    *(f"{error}_{stat}_settled" for error in ERRORS for stat in STATS),
    "time_to_converge",
)
UPDATE_TIME = "update_time"  # the second objective: median filter update time, ms


@dataclass(frozen=True)
class RunScore:
    """One run's values (None for a failure) and why it failed ("" when it did not)."""

    values: tuple[float | None, ...]
    failure: str = ""


def metric_value(metrics: Mapping[str, Any], name: str) -> float | None:
    """The value of `name` (one of METRICS, or UPDATE_TIME) in evaluate's metrics; None when absent."""
    if name == UPDATE_TIME:
        return (metrics.get("update_ms") or {}).get("median")
    if name == "time_to_converge":
        return metrics.get("time_to_converge_s")
    base, _, settled = name.partition("_settled")
    error, _, stat = base.rpartition("_")
    if error not in ERRORS or stat not in STATS:
        raise ValueError(f"unknown metric {name!r}; expected one of {', '.join(METRICS)}")
    block = metrics.get(ERRORS[error]) or {}
    stats = block.get("after_settle" if name.endswith("_settled") else "all") or {}
    return stats.get(stat)


def failure_reason(metrics: Mapping[str, Any]) -> str:
    """Why this run counts as a failure, or "" when it does not."""
    if not metrics.get("updates"):
        final = metrics.get("final_state") or {}
        return "no filter update" + (f" ({final['message']})" if final.get("message") else "")
    reloc = metrics.get("relocalization") or {}
    if reloc:  # the run localized globally (or recovered): its commit must exist and be right
        if reloc.get("commit_stamp") is None:
            return f"no global commit ({reloc.get('state')})"
        check = reloc.get("commit_check") or {}
        if check.get("right") is False:
            return f"wrong global commit ({check.get('position_error_m', math.nan):.2f} m off)"
    if metrics.get("reference") and metrics.get("converged_at") is None:
        return f"did not converge (position error above {metrics.get('converge_tolerance_m', 0.15):g} m at the end)"
    return ""


def run_score(metrics: Mapping[str, Any], objectives: Sequence[str]) -> RunScore:
    """One run's objective values, or a failure with its reason."""
    reason = failure_reason(metrics)
    if reason:
        return RunScore(tuple(None for _ in objectives), reason)
    values = tuple(metric_value(metrics, name) for name in objectives)
    missing = [name for name, v in zip(objectives, values, strict=True) if v is None or not math.isfinite(v)]
    if missing:
        return RunScore(tuple(None for _ in objectives), f"no value for {', '.join(missing)}")
    return RunScore(tuple(float(v) for v in values))


def failed(reason: str, objectives: Sequence[str]) -> RunScore:
    return RunScore(tuple(None for _ in objectives), reason)


def aggregate(scores: Sequence[RunScore]) -> tuple[float, ...]:
    """Per objective, the mean over runs with every failed run counted as FAILURE_PENALTY."""
    if not scores:
        raise ValueError("no runs to aggregate")
    width = len(scores[0].values)
    return tuple(
        sum(FAILURE_PENALTY if s.values[i] is None else s.values[i] for s in scores) / len(scores) for i in range(width)
    )

"""Error metrics of an estimated trajectory against a reference, as plain JSON-ready numbers.

Errors are taken at the estimator's update stamps, against the reference interpolated there
(`ReferencePath.interpolate`): position error is the planar distance, yaw error the absolute wrapped
difference. This is evo's absolute pose error without alignment (Grupp 2017, evo `ape` with no `--align`):
a localizer runs in the map's frame, so aligning would hide exactly the error we measure.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.evaluation.reference import DEFAULT_MAX_GAP, ReferencePath, pose_errors

CONVERGED_POSITION_ERROR = 0.15  # m: "converged" means the position error stays within this from then on
SETTLE_TIME = 10.0  # s after the start: statistics "after settling" leave out the initial transient


def error_stats(errors: np.ndarray) -> dict[str, float] | None:
    """Mean, RMSE and max of errors (None when there are none)."""
    errors = np.asarray(errors, dtype=float).reshape(-1)
    if len(errors) == 0:
        return None
    return {
        "mean": float(np.mean(errors)),
        "rmse": float(np.sqrt(np.mean(errors**2))),
        "max": float(np.max(errors)),
        "count": len(errors),
    }


def converged_at(stamps: np.ndarray, errors: np.ndarray, tolerance: float = CONVERGED_POSITION_ERROR) -> float | None:
    """The first stamp from which on every error is <= tolerance; None when the last error exceeds it."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    errors = np.asarray(errors, dtype=float).reshape(-1)
    if len(errors) == 0:
        return None
    bad = np.flatnonzero(errors > tolerance)
    if len(bad) == 0:
        return float(stamps[0])
    if bad[-1] == len(errors) - 1:
        return None
    return float(stamps[bad[-1] + 1])


def _summary(values: np.ndarray, **quantiles: float) -> dict[str, float] | None:
    values = np.asarray(values, dtype=float).reshape(-1)
    if len(values) == 0:
        return None
    result = {"mean": float(np.mean(values)), "min": float(np.min(values)), "max": float(np.max(values))}
    for name, q in quantiles.items():
        result[name] = float(np.percentile(values, q))
    return result


def compute_metrics(
    stamps: np.ndarray,
    poses: np.ndarray,
    particle_counts: np.ndarray,
    update_ms: np.ndarray,
    reference: ReferencePath | None = None,
    start: float | None = None,
    settle_time: float = SETTLE_TIME,
    tolerance: float = CONVERGED_POSITION_ERROR,
    max_gap: float = DEFAULT_MAX_GAP,
) -> dict[str, Any]:
    """Metrics of filter updates (stamps (K,), poses (K, 3)) against `reference`.

    `start` (s, default the first update) anchors "after settling" (stamps >= start + settle_time) and
    the time to converge (converged_at - start). Updates with no reference sample within `max_gap` s are
    counted as unmatched and left out of the errors.
    """
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if start is None:
        start = float(stamps[0]) if len(stamps) else 0.0
    metrics: dict[str, Any] = {
        "updates": len(stamps),
        "particle_count": _summary(particle_counts),
        "update_ms": _summary(update_ms, median=50.0, p95=95.0),
        "settle_time_s": settle_time,
        "converge_tolerance_m": tolerance,
        "reference_max_gap_s": max_gap,
    }
    if reference is None:
        metrics["reference"] = None
        return metrics
    ref_poses, matched = reference.interpolate(stamps, max_gap=max_gap)
    position, yaw = pose_errors(poses[matched], ref_poses[matched])
    matched_stamps = stamps[matched]
    settled = matched_stamps >= start + settle_time
    converged = converged_at(matched_stamps, position, tolerance)
    metrics["reference"] = {
        "samples": len(reference),
        "matched_updates": int(np.count_nonzero(matched)),
        "unmatched_updates": int(np.count_nonzero(~matched)),
    }
    metrics["position_error_m"] = {"all": error_stats(position), "after_settle": error_stats(position[settled])}
    metrics["yaw_error_rad"] = {"all": error_stats(yaw), "after_settle": error_stats(yaw[settled])}
    metrics["converged_at"] = converged
    metrics["time_to_converge_s"] = None if converged is None else converged - start
    return metrics

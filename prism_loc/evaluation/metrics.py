"""Error metrics of an estimated trajectory against a reference, as plain JSON-ready numbers.

Errors are taken at the stamps of the trajectory (trajectory.tum: the pose at every scan since the first
filter update, `evaluation.trajectory`; a plain list of updates when no trajectory is given), against the
reference interpolated there, with the errors evo's absolute pose error reports without alignment (Grupp 2017,
evo `ape` with no `--align`; a localizer runs in the map's frame, so aligning would hide exactly the error we
measure), in the map frame:

- "position_error_m": the xy distance (evo `--project_to_plane xy`); "yaw_error_rad": the absolute wrapped
  difference of yaw. Both from the planar views, the reference interpolated linearly in x, y and yaw
  (`ReferencePath.interpolate`): laser2d's numbers as they have always been.
- "translation_error_m": the 3D distance; "z_error_m": the absolute height difference; "rotation_error_rad": the
  angle of R_ref^T R_est. From the full poses, the reference interpolated by lerp + slerp
  (`ReferencePath.interpolate_full`). A planar estimate is z = 0, roll = pitch = 0.

Each has mean, median, rmse, max and count, over all matched rows and "after_settle". The same errors at the
filter update stamps alone are kept under "at_updates".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.evaluation.pose3d import lift_planar
from prism_loc.evaluation.reference import DEFAULT_MAX_GAP, ReferencePath, full_pose_errors, pose_errors

CONVERGED_POSITION_ERROR = 0.15  # m: "converged" means the position error stays within this from then on
SETTLE_TIME = 10.0  # s after the start: statistics "after settling" leave out the initial transient


def error_stats(errors: np.ndarray) -> dict[str, float] | None:
    """Mean, median, RMSE and max of errors (None when there are none)."""
    errors = np.asarray(errors, dtype=float).reshape(-1)
    if len(errors) == 0:
        return None
    return {
        "mean": float(np.mean(errors)),
        "median": float(np.median(errors)),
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


def pose_error_metrics(
    stamps: np.ndarray,
    poses: np.ndarray,
    reference: ReferencePath,
    start: float,
    settle_time: float = SETTLE_TIME,
    tolerance: float = CONVERGED_POSITION_ERROR,
    max_gap: float = DEFAULT_MAX_GAP,
    positions: np.ndarray | None = None,
    orientations: np.ndarray | None = None,
) -> dict[str, Any]:
    """Errors of poses (K, 3) at stamps (K,), with their full poses `positions` (K, 3) and `orientations` (K, 4)
    (None: the planar poses lifted, z = 0 and yaw only), against `reference`: matched / unmatched counts, the
    error stats of the module docstring ("all", "after_settle": stamps >= start + settle_time), converged_at and
    time_to_converge_s (from the position error)."""
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    lifted = lift_planar(poses)
    positions = lifted[0] if positions is None else np.asarray(positions, dtype=float).reshape(-1, 3)
    orientations = lifted[1] if orientations is None else np.asarray(orientations, dtype=float).reshape(-1, 4)
    ref_poses, matched = reference.interpolate(stamps, max_gap=max_gap)
    ref_positions, ref_orientations, _ = reference.interpolate_full(stamps, max_gap=max_gap)  # the same matches
    position, yaw = pose_errors(poses[matched], ref_poses[matched])
    full = full_pose_errors(
        positions[matched], orientations[matched], ref_positions[matched], ref_orientations[matched]
    )
    matched_stamps = stamps[matched]
    settled = matched_stamps >= start + settle_time
    converged = converged_at(matched_stamps, position, tolerance)
    errors = {
        "position_error_m": position,
        "yaw_error_rad": yaw,
        "translation_error_m": full.translation,
        "z_error_m": full.z,
        "rotation_error_rad": full.rotation,
    }
    return {
        "matched": int(np.count_nonzero(matched)),
        "unmatched": int(np.count_nonzero(~matched)),
        **{name: {"all": error_stats(e), "after_settle": error_stats(e[settled])} for name, e in errors.items()},
        "converged_at": converged,
        "time_to_converge_s": None if converged is None else converged - start,
    }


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
    trajectory: tuple[np.ndarray, ...] | None = None,
    positions: np.ndarray | None = None,
    orientations: np.ndarray | None = None,
) -> dict[str, Any]:
    """Metrics of filter updates (stamps (K,), poses (K, 3); full poses `positions` (K, 3), `orientations`
    (K, 4), None: planar) and of `trajectory` (stamps (N,), poses (N, 3)[, positions (N, 3), orientations (N, 4)]:
    the pose at every scan; default the updates) against `reference`.

    Top-level errors ("position_error_m", "yaw_error_rad", "converged_at", "time_to_converge_s") are the
    trajectory's; "at_updates" holds the same at the update stamps. "updates" counts the updates (their stamps in
    "update_stamps"), "poses" the trajectory's rows. `start` (s, default the first trajectory stamp) anchors
    "after settling" (stamps >= start + settle_time) and the time to converge (converged_at - start). Poses with
    no reference sample within `max_gap` s are counted as unmatched and left out of the errors.
    """
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if trajectory is None:
        trajectory = (stamps, poses, positions, orientations)
    row_stamps = np.asarray(trajectory[0], dtype=float).reshape(-1)
    row_poses = np.asarray(trajectory[1], dtype=float).reshape(-1, 3)
    row_full = {"positions": None, "orientations": None}
    if len(trajectory) == 4:
        row_full = {"positions": trajectory[2], "orientations": trajectory[3]}
    if start is None:
        start = float(row_stamps[0]) if len(row_stamps) else float(stamps[0]) if len(stamps) else 0.0
    metrics: dict[str, Any] = {
        "updates": len(stamps),
        "poses": len(row_stamps),
        "particle_count": _summary(particle_counts),
        "update_ms": _summary(update_ms, median=50.0, p95=95.0),
        "settle_time_s": settle_time,
        "converge_tolerance_m": tolerance,
        "reference_max_gap_s": max_gap,
    }
    if reference is None:
        metrics["reference"] = None
    else:
        limits = {"settle_time": settle_time, "tolerance": tolerance, "max_gap": max_gap}
        rows = pose_error_metrics(row_stamps, row_poses, reference, start, **limits, **row_full)
        full = {"positions": positions, "orientations": orientations}
        at_updates = pose_error_metrics(stamps, poses, reference, start, **limits, **full)
        metrics["reference"] = {
            "samples": len(reference),
            "matched_poses": rows.pop("matched"),
            "unmatched_poses": rows.pop("unmatched"),
            "matched_updates": at_updates.pop("matched"),
            "unmatched_updates": at_updates.pop("unmatched"),
        }
        metrics.update(rows)
        metrics["at_updates"] = at_updates
    metrics["update_stamps"] = stamps.tolist()
    return metrics

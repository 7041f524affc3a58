"""The metrics of a replayed session, as `evaluate` reports them: one function for evaluate, tune, compare and tests.

`compute_metrics` over the session's filter updates and its pose at every scan (`Session.scan_trajectory`), against
its reference. "After settling" and the time to converge count from when the filter got its pose: the relocalization
commit when a global search committed, else the first seed (the log's /initialpose or --initial-pose); from the log's
start they would include the wait for a seed.
"""

from __future__ import annotations

from typing import Any

from prism_loc.evaluation.metrics import SETTLE_TIME, compute_metrics
from prism_loc.evaluation.reference import ReferencePath
from prism_loc.evaluation.relocalization import relocalization_metrics


def session_reference(session: Any) -> ReferencePath | None:
    """The session's reference poses (planar and full) as one path; None when the log has none."""
    rows, full = session.reference_path(), session.reference_poses()  # (K, 4) planar, (K, 8) full
    if not len(rows):
        return None
    return ReferencePath(rows[:, 0], rows[:, 1:], full[:, 1:4], full[:, 4:])


def session_metrics(session: Any, settle_time: float = SETTLE_TIME) -> dict[str, Any]:
    """`compute_metrics` of the session as replayed so far, plus "settle_from", "converge_from" ({"what", "stamp"})
    and "relocalization" (`relocalization_metrics`, None when no search ran)."""
    updates, trajectory = session.update_arrays(), session.scan_trajectory()
    reference = session_reference(session)
    relocalization = relocalization_metrics(session.estimator.state(), session.start, reference, at_end_of_log=True)
    commit = None if relocalization is None else relocalization["commit_stamp"]
    metrics = compute_metrics(
        updates.stamp, updates.pose, updates.particle_count, updates.update_ms,
        reference=reference, start=session.start if commit is None else commit, settle_time=settle_time,
        trajectory=(trajectory.stamp, trajectory.pose, trajectory.position, trajectory.orientation),
        positions=updates.position, orientations=updates.orientation,
    )  # fmt: skip
    metrics["settle_from"] = "start" if commit is None else "relocalization commit"
    seeds = session.seed_stamps()
    converge_from = commit if commit is not None else (float(seeds[0]) if len(seeds) else None)
    if metrics.get("converged_at") is not None and converge_from is not None:
        metrics["time_to_converge_s"] = max(0.0, metrics["converged_at"] - converge_from)
    metrics["converge_from"] = (
        {"what": "relocalization commit", "stamp": commit}
        if commit is not None
        else {"what": "initial pose", "stamp": converge_from}
        if converge_from is not None
        else {"what": "start of the log (no pose was given)", "stamp": session.start}
    )
    metrics["relocalization"] = relocalization
    return metrics

"""The "relocalization" object of metrics.json: what a global localization decided, when, where, from what
evidence, and (with a reference) whether it was right.

Everything is read from the estimator's `EstimatorState` (its candidates, scores, posteriors, status and
`reloc_*` diagnostics), so any backend that fills those is evaluated the same way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.evaluation.reference import DEFAULT_MAX_GAP, ReferencePath, pose_errors

# A commit is "right" when it lies within these of the reference at the commit's stamp. Wider than the
# tracking bounds on purpose: the question is whether the search chose the right place (the right one of
# two twin rooms is 6 m from the wrong one), not how finely it fit; the filter refines from there.
RIGHT_COMMIT_POSITION = 0.5  # m
RIGHT_COMMIT_YAW = 0.2  # rad
SKIPPED_PREFIX = "reloc_skipped: "


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


DECIDED = ("committed", "ambiguous")


def relocalization_metrics(
    state: EstimatorState,
    start: float,
    reference: ReferencePath | None = None,
    max_gap: float = DEFAULT_MAX_GAP,
    at_end_of_log: bool = False,
) -> dict[str, Any] | None:
    """The JSON-ready report of the state's relocalization; None when the estimator never ran one.

    `start` (s) is the log's start: the commit time is reported both as a stamp and as s since it. With
    `at_end_of_log`, a search still undecided ("pending: waiting for motion", "verifying k/n") is reported as
    "ambiguous": its scans ran out before one hypothesis dominated (issue 5), and `undecided_at_end` says where
    it stood.
    """
    if state.relocalization is None:
        return None
    undecided = at_end_of_log and state.relocalization not in DECIDED
    d = state.diagnostics
    candidates = np.zeros((0, 3)) if state.candidates is None else np.asarray(state.candidates, dtype=float)
    scores = np.zeros(0) if state.candidate_scores is None else np.asarray(state.candidate_scores, dtype=float)
    posteriors = np.zeros(0) if state.candidate_posteriors is None else state.candidate_posteriors
    index = int(d.get("reloc_committed_index", -1.0))
    committed = state.relocalization == "committed" and 0 <= index < len(candidates)
    commit_stamp = _finite_or_none(d.get("reloc_committed_stamp")) if committed else None
    pose = candidates[index] if committed else None
    report: dict[str, Any] = {
        "state": "ambiguous" if undecided else state.relocalization,
        "undecided_at_end": state.relocalization if undecided else None,
        "started_stamp": _finite_or_none(d.get("reloc_started_stamp")),
        "commit_stamp": commit_stamp,
        "commit_time_s": None if commit_stamp is None else commit_stamp - start,
        "committed_pose": None if pose is None else [float(v) for v in pose],
        "candidates": [
            {"pose": [float(v) for v in candidates[k]], "score": float(scores[k]), "posterior": float(posteriors[k])}
            for k in range(len(candidates))
        ],
        "scans_used": int(d.get("reloc_scans_used", 0.0)),
        "scans_skipped": int(d.get("reloc_scans_skipped", 0.0)),
        "skipped_reasons": {k[len(SKIPPED_PREFIX) :]: int(v) for k, v in d.items() if k.startswith(SKIPPED_PREFIX)},
        "search_time_s": float(d.get("reloc_search_s", 0.0)),
        "commit_check": None,
    }
    if pose is not None and reference is not None and len(reference):
        report["commit_check"] = check_commit(pose, commit_stamp, reference, max_gap)
    return report


def check_commit(pose: np.ndarray, stamp: float, reference: ReferencePath, max_gap: float) -> dict[str, Any]:
    """Errors of a committed pose against the reference at its stamp, and whether they are within the bounds."""
    ref, matched = reference.interpolate(np.array([stamp]), max_gap=max_gap)
    check: dict[str, Any] = {
        "position_tolerance_m": RIGHT_COMMIT_POSITION,
        "yaw_tolerance_rad": RIGHT_COMMIT_YAW,
        "reference_pose": None,
        "position_error_m": None,
        "yaw_error_rad": None,
        "right": None,  # unknown: no reference sample within max_gap of the commit
    }
    if matched[0]:
        position, yaw = pose_errors(np.asarray(pose).reshape(1, 3), ref)
        check.update(
            reference_pose=[float(v) for v in ref[0]],
            position_error_m=float(position[0]),
            yaw_error_rad=float(yaw[0]),
            right=bool(position[0] <= RIGHT_COMMIT_POSITION and yaw[0] <= RIGHT_COMMIT_YAW),
        )
    return check

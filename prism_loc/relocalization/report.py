"""What a global localization reports in a backend's `EstimatorState`, the same for laser2d's and the 3D one:
the candidates, their scores and posteriors, the status, and the `reloc_*` diagnostics that `diagnostics.py`
(`relocalization`, `relocalization_scans_used`, `relocalization_scans_skipped`) and
`evaluation/relocalization.py` read."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from prism_loc.backend import EstimatorState


def report_relocalization(
    state: EstimatorState,
    *,
    status: str,
    candidates: np.ndarray,
    scores: np.ndarray,
    posteriors: np.ndarray,
    search_time_s: float,
    scans_used: int,
    skipped: Mapping[str, int],
    started: float | None,
    committed_stamp: float | None,
    committed_index: int | None,
) -> None:
    """Fill `state`'s candidates (K, 3) x y yaw, scores (K,), posteriors (K,), status, message and diagnostics."""
    d, nan = state.diagnostics, float("nan")
    state.candidates = candidates
    state.candidate_scores = scores
    state.candidate_posteriors = posteriors
    state.relocalization = status
    d["reloc_search_s"] = search_time_s
    d["reloc_scans_used"] = float(scans_used)
    d["reloc_scans_skipped"] = float(sum(skipped.values()))
    for reason, count in sorted(skipped.items()):
        d[f"reloc_skipped: {reason}"] = float(count)
    d["reloc_started_stamp"] = nan if started is None else started
    d["reloc_committed_stamp"] = nan if committed_stamp is None else committed_stamp
    # Which of `candidates` was committed (-1: none), so a reader needs no other accessor for its pose.
    d["reloc_committed_index"] = -1.0 if committed_index is None else float(committed_index)
    if status == "ambiguous":
        best = float(np.max(posteriors)) if len(posteriors) else float("nan")
        state.level = "WARN"
        state.message = f"relocalization ambiguous after {scans_used} scans: best posterior {best:.2f}"
    elif status != "committed":
        state.message = f"relocalization {status}"

"""Global relocalization as a small state machine: search once, verify over moving scans, then decide.

    searching --(candidates found)--> pending: waiting for motion --(a counted scan)--> verifying k/n
    verifying --(k >= bbs_verify_scans, best posterior >= bbs_commit_posterior)--> committed
    verifying --(k reaches bbs_verify_max_scans undecided)--> ambiguous

"committed" and "ambiguous" are final until the next `start()`: an ambiguous verification reports its
candidates and posteriors and does not re-seed itself (a new search on the same evidence would only give
the same twins again). After a commit the committed pose keeps following the odometry, so it is always the
pose at the last scan's stamp. No randomness anywhere: the same scans give the same numbers.
"""

from __future__ import annotations

import copy
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.relocalization.bbs import BranchAndBoundMatcher, MatchResult
from prism_loc.relocalization.params import RelocalizationParams
from prism_loc.relocalization.report import report_relocalization
from prism_loc.relocalization.verify import Hypotheses, HypothesisVerifier, moved_enough

MIN_SEARCH_POINTS = 10  # fewer subsampled points cannot pin down x, y and yaw; such scans are skipped
# The parameters the matcher's likelihood tables are built from: changing one rebuilds them (0.07 s for a
# 30 m x 20 m map at 0.05 m, 0.8 s for 100 m x 100 m); the others are read at each search.
TABLE_FIELDS = ("bbs_depth", "bbs_likelihood_std", "bbs_require_free")


@dataclass
class _State:
    status: str = "searching"
    started: float | None = None  # s, stamp given to start()
    prior: np.ndarray | None = None  # (3,) centre of a windowed search, map frame
    last_stamp: float | None = None
    search: MatchResult | None = None
    search_odom: np.ndarray | None = None  # (3,) odometry at the last search attempt
    hypotheses: Hypotheses | None = None
    committed_index: int | None = None
    committed_stamp: float | None = None
    searches: int = 0
    scans_used: int = 0
    skipped: Counter = field(default_factory=Counter)  # reason -> scans


class GlobalLocalizer:
    """Finds the robot on the map with no prior: branch-and-bound candidates, then multi-scan verification."""

    def __init__(self, params: RelocalizationParams, grid: OccupancyGrid) -> None:
        self.params = params
        self.matcher = BranchAndBoundMatcher(params, grid)
        self.verifier = HypothesisVerifier(self.matcher)
        self._s = _State()

    def set_params(self, params: RelocalizationParams) -> None:
        """New parameters from the next scan on; a running verification keeps its hypotheses and evidence."""
        if any(getattr(params, name) != getattr(self.params, name) for name in TABLE_FIELDS):
            self.matcher = BranchAndBoundMatcher(params, self.matcher.grid)
            self.verifier = HypothesisVerifier(self.matcher)
        self.params = self.matcher.params = self.verifier.params = params

    def start(self, stamp: float, prior: np.ndarray | None = None) -> None:
        """Forget everything and search again at the next scan.

        With a `prior` pose (3,) (map frame) and bbs_window_linear > 0 the search covers only that square
        (and bbs_window_angular around the prior's yaw); otherwise the whole map and every heading.
        """
        self._s = _State(
            started=float(stamp), prior=None if prior is None else np.asarray(prior, dtype=float).reshape(3)
        )

    def add_scan(self, stamp: float, points_base: np.ndarray, odom_pose: np.ndarray) -> str:
        """Feed one scan: valid endpoints (M, 2) in the base frame and the odometry pose (3,) at its stamp.

        The endpoints should be de-skewed to the stamp (each beam moved by the odometry between its own time
        and the stamp): a robot turning at 1 rad/s sweeps 0.1 rad during a 10 Hz scan, which would otherwise
        bias every yaw by half of that.
        """
        s = self._s
        s.last_stamp = float(stamp)
        odom_pose = np.asarray(odom_pose, dtype=float).reshape(3)
        if s.hypotheses is not None:
            self.verifier.propagate(s.hypotheses, odom_pose)
        if s.status in ("committed", "ambiguous"):
            s.skipped["decided"] += 1
            return s.status
        points = self.verifier.subsample(points_base)
        if len(points) < MIN_SEARCH_POINTS:
            s.skipped[f"fewer than {MIN_SEARCH_POINTS} points"] += 1
            return s.status
        if s.hypotheses is None:
            self._search(points, odom_pose)
        elif not self.verifier.moved_enough(s.hypotheses):
            s.skipped["waiting for motion"] += 1
        else:
            self.verifier.count_scan(s.hypotheses, points)
            s.scans_used += 1
            self._decide(float(stamp))
        return s.status

    def _search(self, points: np.ndarray, odom_pose: np.ndarray) -> None:
        s = self._s
        if s.search_odom is not None and not moved_enough(self.params, s.search_odom, odom_pose):
            # A failed search is retried only once the robot has moved: the same view gives the same answer.
            s.skipped["waiting for motion"] += 1
            return
        s.search = self.matcher.match(points, center=s.prior)
        s.search_odom = odom_pose.copy()
        s.searches += 1
        s.scans_used += 1
        if len(s.search.poses):
            s.hypotheses = self.verifier.begin(s.search.poses, points, odom_pose)
            s.status = "pending: waiting for motion"

    def _decide(self, stamp: float) -> None:
        s, p = self._s, self.params
        posteriors = self.verifier.posteriors(s.hypotheses)
        best = int(np.argmax(posteriors))
        counted = s.hypotheses.counted
        fits = s.hypotheses.last_scores[best] >= p.bbs_min_score  # a lone candidate must still match
        if counted >= p.bbs_verify_scans and posteriors[best] >= p.bbs_commit_posterior and fits:
            s.status, s.committed_index, s.committed_stamp = "committed", best, stamp
        elif counted >= p.bbs_verify_max_scans:
            s.status = "ambiguous"
        else:
            goal = p.bbs_verify_scans if counted < p.bbs_verify_scans else p.bbs_verify_max_scans
            s.status = f"verifying {counted}/{goal}"

    # --- what the studio and the session read ---
    @property
    def status(self) -> str:
        return self._s.status

    @property
    def candidates(self) -> np.ndarray:
        """(K, 3) hypotheses at the last scan (map frame); the search's poses before any motion."""
        return np.zeros((0, 3)) if self._s.hypotheses is None else self._s.hypotheses.poses.copy()

    @property
    def scores(self) -> np.ndarray:
        """(K,) mean per-point scores of the candidates in the search scan, [0, 1]."""
        return np.zeros(0) if self._s.search is None else self._s.search.scores.copy()

    @property
    def posteriors(self) -> np.ndarray:
        return np.zeros(0) if self._s.hypotheses is None else self.verifier.posteriors(self._s.hypotheses)

    @property
    def committed_pose(self) -> np.ndarray | None:
        s = self._s
        return None if s.committed_index is None else s.hypotheses.poses[s.committed_index].copy()

    @property
    def committed_stamp(self) -> float | None:
        return self._s.committed_stamp

    @property
    def started_stamp(self) -> float | None:
        """The stamp given to the last `start()`; None before the first."""
        return self._s.started

    @property
    def search_time_s(self) -> float:
        return 0.0 if self._s.search is None else self._s.search.search_time_s

    @property
    def last_search(self) -> MatchResult | None:
        return self._s.search

    @property
    def scans_used(self) -> int:
        """Scans whose evidence entered the decision: the search scan(s) and the counted ones."""
        return self._s.scans_used

    @property
    def scans_skipped(self) -> int:
        return sum(self._s.skipped.values())

    @property
    def skipped_reasons(self) -> dict[str, int]:
        return dict(self._s.skipped)

    def fill_state(self, state: EstimatorState) -> None:
        """Copy what the studio draws (candidates, scores, posteriors, status) into a backend's state."""
        s = self._s
        shift = s.hypotheses.shifts[-1] if s.hypotheses is not None and s.hypotheses.shifts else None
        report_relocalization(
            state,
            status=self.status,
            candidates=self.candidates,
            scores=self.scores,
            posteriors=self.posteriors,
            search_time_s=self.search_time_s,
            scans_used=self.scans_used,
            skipped=s.skipped,
            started=s.started,
            committed_stamp=s.committed_stamp,
            committed_index=s.committed_index,
        )
        if shift is not None:
            state.diagnostics["reloc_rematch_shift_m"] = shift

    def snapshot(self) -> _State:
        """A deep copy of all state; `restore` of it, then the same scans, gives identical results."""
        return copy.deepcopy(self._s)

    def restore(self, snapshot: _State) -> None:
        self._s = copy.deepcopy(snapshot)

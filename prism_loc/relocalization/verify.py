"""Multi-scan verification: candidate poses carried forward by odometry until the scans tell them apart.

Each hypothesis k moves with the odometry, pose_k <- pose_k (+) (odom_prev^-1 (+) odom_now) (Thrun et al.
sec. 5.4's odometry as a relative motion), is re-matched in a small window around it on every counted scan
so odometry drift does not kill the right one, and adds the scan's log-likelihood

    l_k = sum_points log(floor + (1 - floor) * g(point))      (g the likelihood field in [0, 1])

(a likelihood-field model with a random-measurement floor, Thrun et al. eq. 6.13 / table 6.3). The posterior
over hypotheses is softmax(sum_k l / temperature): the temperature tempers the evidence of correlated beams.
A scan counts only after enough odometry motion since the last counted one (the motion gate): scans taken
standing still carry the same information again and would make a twin look decided when it is not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prism_loc.geometry import between, compose, wrap_angle
from prism_loc.relocalization.bbs import BranchAndBoundMatcher, subsample_scan
from prism_loc.relocalization.likelihood_pyramid import SCORE_MAX
from prism_loc.relocalization.params import RelocalizationParams


def moved_enough(params: RelocalizationParams, odom_from: np.ndarray, odom_to: np.ndarray) -> bool:
    """bbs_verify_min_translation or bbs_verify_min_rotation of odometry from `odom_from` to `odom_to`."""
    delta = between(odom_from, odom_to)
    return bool(
        np.hypot(delta[0], delta[1]) >= params.bbs_verify_min_translation
        or abs(float(wrap_angle(delta[2]))) >= params.bbs_verify_min_rotation
    )


@dataclass
class Hypotheses:
    """The verifier's whole state (plain arrays, deep-copied by snapshots)."""

    poses: np.ndarray  # (K, 3) map frame at the last scan
    log_likelihood: np.ndarray  # (K,) summed over the search scan and the counted scans
    last_scores: np.ndarray  # (K,) mean per-point score at the last counted (or search) scan, [0, 1]
    odom: np.ndarray  # (3,) odometry pose at the last scan
    odom_at_count: np.ndarray  # (3,) odometry pose at the last counted (or search) scan
    counted: int = 0
    shifts: list[float] = field(default_factory=list)  # m, re-match corrections of the best hypothesis


class HypothesisVerifier:
    """Scores hypotheses against scans; holds no state of its own beyond the matcher (see `Hypotheses`)."""

    def __init__(self, matcher: BranchAndBoundMatcher) -> None:
        self.matcher = matcher
        self.params = matcher.params

    def point_scores(self, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(N, M) likelihood field in [0, 1] at the map cells of `points` (M, 2) seen from `poses` (N, 3)."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        world = np.stack(
            [poses[:, 0:1] + c * points[:, 0] - s * points[:, 1], poses[:, 1:2] + s * points[:, 0] + c * points[:, 1]],
            axis=-1,
        )
        cells = self.matcher.grid.world_to_cell(world) + self.matcher.pyramid.pad
        pyramid = self.matcher.pyramid
        return pyramid.lookup(pyramid.scores(1), cells[..., 0], cells[..., 1]) / float(SCORE_MAX)

    def log_likelihood(self, poses: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) scan log-likelihoods of `poses` and (N,) their mean per-point scores."""
        g = self.point_scores(poses, points)
        floor = self.params.bbs_verify_random_floor
        return np.log(floor + (1.0 - floor) * g).sum(axis=1), g.mean(axis=1)

    def subsample(self, points_base: np.ndarray) -> np.ndarray:
        return subsample_scan(points_base, self.params.bbs_scan_voxel, self.params.bbs_max_points)

    def begin(self, poses: np.ndarray, points: np.ndarray, odom_pose: np.ndarray) -> Hypotheses:
        """Hypotheses at the search scan, with that scan's evidence as their prior."""
        log_likelihood, scores = self.log_likelihood(poses, points)
        odom = np.asarray(odom_pose, dtype=float).copy()
        return Hypotheses(np.array(poses, dtype=float).reshape(-1, 3), log_likelihood, scores, odom, odom.copy())

    def propagate(self, hyp: Hypotheses, odom_pose: np.ndarray) -> None:
        """Move every hypothesis by the odometry since the last scan."""
        odom_pose = np.asarray(odom_pose, dtype=float)
        hyp.poses = compose(hyp.poses, between(hyp.odom, odom_pose))
        hyp.odom = odom_pose.copy()

    def moved_enough(self, hyp: Hypotheses) -> bool:
        """The motion gate since the last counted scan."""
        return moved_enough(self.params, hyp.odom_at_count, hyp.odom)

    def count_scan(self, hyp: Hypotheses, points: np.ndarray) -> None:
        """Re-match each hypothesis in its small window, then add the scan's evidence."""
        p = self.params
        if p.bbs_verify_window_linear > 0.0 or p.bbs_verify_window_angular > 0.0:
            before = hyp.poses.copy()
            for k in range(len(hyp.poses)):  # K hypotheses (<= 50), each one vectorised search
                found = self.matcher.match(
                    points,
                    center=hyp.poses[k],
                    window_linear=max(p.bbs_verify_window_linear, 1e-9),  # > 0 keeps the search local
                    window_angular=p.bbs_verify_window_angular,
                    top_k=1,
                    min_score=0.0,
                )
                if len(found.poses):  # none when the window holds no free cell: keep the odometry's pose
                    hyp.poses[k] = found.poses[0]
            best = int(np.argmax(hyp.log_likelihood))
            hyp.shifts.append(float(np.hypot(*(hyp.poses[best, :2] - before[best, :2]))))
        log_likelihood, scores = self.log_likelihood(hyp.poses, points)
        hyp.log_likelihood = hyp.log_likelihood + log_likelihood
        hyp.last_scores = scores
        hyp.odom_at_count = hyp.odom.copy()
        hyp.counted += 1

    def posteriors(self, hyp: Hypotheses) -> np.ndarray:
        """(K,) softmax of the summed log-likelihoods over the temperature."""
        z = hyp.log_likelihood / self.params.bbs_verify_temperature
        w = np.exp(z - z.max())
        return w / w.sum()

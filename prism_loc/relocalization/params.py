"""The tuning surface of global relocalization: branch-and-bound search and multi-scan verification.

The fields of the search are prefixed `bbs_` so a backend's parameter class can subclass
`RelocalizationParams` and carry these next to its own fields without clashes (every field has a
default, as dataclass inheritance requires); `global_localization_at_start` is the one trigger, for every
backend that subclasses it. Defaults follow Hess et al. 2016 (Cartographer, sec. V: depth 7) where the
paper gives a value; the rest are ours, with the reason beside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from prism_loc.params import param

_GROUP = "relocalization"


@dataclass(frozen=True)
class GlobalSearchParams:
    """The search, its candidates and the verification's decision: what every global localization shares (laser2d's
    and the 3D backends', `prism_loc.global3d.params`, which take other defaults)."""

    # --- when ---
    global_localization_at_start: bool = param(
        False,
        doc="without an initial pose, localize globally from the first scan (an initial pose cancels it)",
        group=_GROUP,
    )
    # --- the search (branch and bound over x, y, yaw) ---
    bbs_window_linear: float = param(
        0.0,
        doc="half-size of the square searched around a prior pose; 0 searches the whole map",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=1000.0,
        step=0.1,
    )
    bbs_window_angular: float = param(
        math.pi,
        doc="half-width of the headings searched around a prior yaw; pi searches all headings",
        group=_GROUP,
        unit="rad",
        low=0.0,
        high=math.pi,
        step=0.01,
    )
    bbs_depth: int = param(
        7,
        doc="branch-and-bound tree depth: the coarsest node covers 2^depth x 2^depth cells (Hess et al. 2016 use 7)",
        group=_GROUP,
        low=1,
        high=12,
        step=1,
    )
    bbs_angular_step: float = param(
        0.0,
        doc="yaw step of the search; 0 derives it from the scan's range, acos(1 - r^2 / (2 d_max^2)) (Hess eq. 7)",
        group=_GROUP,
        unit="rad",
        low=0.0,
        high=0.5,
        step=0.001,
    )
    bbs_scan_voxel: float = param(
        0.1,
        doc="voxel size of the scan subsample used by the search (one point per occupied voxel); 0 keeps all points",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=2.0,
        step=0.01,
    )
    bbs_max_points: int = param(
        100,
        doc="at most this many subsampled points per search (evenly strided; Cartographer's loop closure keeps 100)",
        group=_GROUP,
        low=10,
        high=5000,
        step=10,
    )
    bbs_likelihood_std: float = param(
        0.15,
        doc="standard deviation of the Gaussian likelihood field around occupied cells (the score grid)",
        group=_GROUP,
        unit="m",
        low=0.01,
        high=2.0,
        step=0.01,
    )
    bbs_require_free: bool = param(
        True,
        doc="only consider poses whose cell is known free (a robot cannot stand in a wall or in unknown space)",
        group=_GROUP,
    )
    # --- the candidates ---
    bbs_top_k: int = param(
        5,
        doc="number of distinct candidates (best local maxima of the score) handed to verification",
        group=_GROUP,
        low=1,
        high=50,
        step=1,
    )
    bbs_min_score: float = param(
        0.5,
        doc="a candidate needs at least this mean per-point score (0..1)",
        group=_GROUP,
        low=0.0,
        high=1.0,
        step=0.01,
    )
    bbs_min_score_ratio: float = param(
        0.8,
        doc="a candidate needs at least this fraction of the best candidate's score; it also ends the search early",
        group=_GROUP,
        low=0.0,
        high=1.0,
        step=0.01,
    )
    bbs_separation_distance: float = param(
        1.0,
        doc="two candidates closer than this and closer than bbs_separation_angle in yaw are the same",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=50.0,
        step=0.05,
    )
    bbs_separation_angle: float = param(
        0.5,
        doc="two candidates closer than this in yaw and closer than bbs_separation_distance are the same",
        group=_GROUP,
        unit="rad",
        low=0.0,
        high=math.pi,
        step=0.01,
    )
    # --- verification over several scans ---
    bbs_verify_scans: int = param(
        3,
        doc="counted scans (after the motion gate) before a hypothesis may be committed",
        group=_GROUP,
        low=1,
        high=100,
        step=1,
    )
    bbs_verify_max_scans: int = param(
        40,
        doc="counted scans after which an undecided verification is reported ambiguous (40: ~12 m or 2 turns of motion)",
        group=_GROUP,
        low=1,
        high=1000,
        step=1,
    )
    bbs_verify_min_translation: float = param(
        0.3,
        doc="odometry translation since the last counted scan for a scan to count (or bbs_verify_min_rotation)",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=10.0,
        step=0.05,
    )
    bbs_verify_min_rotation: float = param(
        0.3,
        doc="odometry rotation since the last counted scan for a scan to count (or bbs_verify_min_translation)",
        group=_GROUP,
        unit="rad",
        low=0.0,
        high=math.pi,
        step=0.05,
    )
    bbs_commit_posterior: float = param(
        0.95,
        doc="commit the best hypothesis once its posterior reaches this",
        group=_GROUP,
        low=0.5,
        high=1.0,
        step=0.01,
    )
    bbs_verify_temperature: float = param(
        20.0,
        doc="posterior = softmax(summed log-likelihood / temperature); beams are correlated, so > 1 tempers them",
        group=_GROUP,
        low=0.1,
        high=10000.0,
        step=0.1,
    )


@dataclass(frozen=True)
class RelocalizationParams(GlobalSearchParams):
    """laser2d's: the shared fields plus the likelihood-field verification's own."""

    bbs_verify_random_floor: float = param(
        0.05,
        doc="per-point likelihood floor, as z_rand in Thrun et al. eq. 6.13: one stray point cannot veto a pose",
        group=_GROUP,
        low=0.001,
        high=1.0,
        step=0.001,
    )
    bbs_verify_window_linear: float = param(
        0.15,
        doc="half-size of the small re-match around each hypothesis per counted scan (absorbs odometry drift)",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=2.0,
        step=0.01,
    )
    bbs_verify_window_angular: float = param(
        0.05,
        doc="half-width in yaw of the small re-match around each hypothesis per counted scan",
        group=_GROUP,
        unit="rad",
        low=0.0,
        high=1.0,
        step=0.01,
    )

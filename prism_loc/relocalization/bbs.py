"""Branch-and-bound scan matching over (x, y, yaw): the exact best poses of a scan in a map.

After Olson 2009 ("Real-time correlative scan matching") and Hess et al. 2016 (Cartographer, "Real-time
loop closure in 2D LIDAR SLAM", sec. V). The finest grid of poses is: yaws `yaw0 + k * step` (step from
Hess eq. 7 unless given), positions `(x0 + ix * r, y0 + iy * r)` in the map's grid frame (r the map
resolution). A pose's score is the sum of the likelihood field over the cells of its scan points, where a
point's cell is `floor((R(yaw) p + (x0, y0)) / r) + (iy, ix)`: the rotated scan is rasterised once per
yaw and translations are integer cell offsets (Hess sec. V-A), so the score of a block of 2^h x 2^h
translations is bounded from above, exactly, by the same sum on the block-maximum table (eq. 14).

The tree search itself (yaw groups on the upper levels, a falling threshold instead of a heap) is in
search_tree.py; this module prepares the scan and the finest grid of poses and turns leaves into poses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import between, compose
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.relocalization.likelihood_pyramid import SCORE_MAX, LikelihoodPyramid
from prism_loc.relocalization.params import GlobalSearchParams
from prism_loc.relocalization.search_tree import PoseGrid, TreeSearch, yaw_groups

_REACH_STEP = 4.0  # m: the pyramid's frame grows in steps of this, so scans of similar range share it


@dataclass
class MatchResult:
    """The K best separated poses of one search, best first."""

    poses: np.ndarray  # (K, 3) map frame x, y, yaw (m, m, rad)
    scores: np.ndarray  # (K,) mean per-point score in [0, 1]
    points_used: int  # scan points after subsampling
    angular_step: float  # rad, yaw spacing of the finest grid
    yaw_count: int  # yaws searched
    nodes_evaluated: int  # bounds and leaf scores computed
    leaves_above_threshold: int  # leaves of the finest grid scoring >= final_threshold
    final_threshold: float  # mean per-point score of the last round
    search_time_s: float


def subsample_scan(points: np.ndarray, voxel: float, max_points: int) -> np.ndarray:
    """(M', 2) the first point of each occupied voxel (Hess sec. IV's voxel filter), then evenly strided."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    points = points[np.isfinite(points).all(axis=1)]
    if voxel > 0.0 and len(points):
        keys = np.floor(points / voxel).astype(np.int64)
        _, first = np.unique(keys, axis=0, return_index=True)
        points = points[np.sort(first)]  # keep scan order: deterministic and spatially spread
    if len(points) > max_points:
        points = points[np.linspace(0, len(points) - 1, max_points).round().astype(np.int64)]
    return points


def angular_step_for(points: np.ndarray, resolution: float) -> float:
    """Yaw step that moves the farthest point by at most one cell: acos(1 - r^2 / (2 d_max^2)), Hess eq. 7."""
    d_max = float(np.max(np.hypot(points[:, 0], points[:, 1])))
    if d_max <= resolution:
        return math.pi / 4.0  # all points within one cell of the sensor: yaw is barely observable
    return math.acos(1.0 - resolution**2 / (2.0 * d_max**2))


class BranchAndBoundMatcher:
    """Exact global (or windowed) scan matching on one map; the pyramid is built once here."""

    def __init__(self, params: GlobalSearchParams, grid: OccupancyGrid, reach: float = 0.0) -> None:
        """`reach` (m): the scan range to prepare for; the pyramid grows on demand when a scan reaches further."""
        self.params = params
        self.grid = grid
        self.pyramid = self._build(reach)

    def _build(self, reach: float) -> LikelihoodPyramid:
        p = self.params
        reach = _REACH_STEP * math.ceil(reach / _REACH_STEP)
        pyramid = LikelihoodPyramid.build(self.grid, p.bbs_depth, p.bbs_likelihood_std, p.bbs_require_free, reach)
        if p.bbs_angular_step == 0.0:
            # With Hess eq. 7 the farthest point moves just over one cell per yaw step whatever the range, so
            # every scan needs the same block sizes: make them now, with the map, not in the first search.
            group, radius = yaw_groups(p.bbs_depth, 1.0 + 1e-9)
            for h in range(p.bbs_depth + 1):
                pyramid.scores(2**h + 2 * radius[h])
                pyramid.valid(2**h)
        return pyramid

    def match(
        self,
        points_base: np.ndarray,
        center: np.ndarray | None = None,
        window_linear: float | None = None,
        window_angular: float | None = None,
        top_k: int | None = None,
        min_score: float | None = None,
        min_ratio: float | None = None,
    ) -> MatchResult:
        """The best `top_k` separated poses of the scan `points_base` (M, 2) (base frame, m).

        Without `center` (or with a zero linear window) every cell of the map is searched; with it, a square
        of half-size `window_linear` (m) around `center` (3,) (map frame). Yaws cover the full circle unless
        `window_angular` (rad) < pi, then center's yaw +- that. Unset arguments come from the parameters.
        """
        start = time.perf_counter()
        p = self.params
        window_linear = p.bbs_window_linear if window_linear is None else window_linear
        window_angular = p.bbs_window_angular if window_angular is None else window_angular
        top_k = p.bbs_top_k if top_k is None else top_k
        min_score = p.bbs_min_score if min_score is None else min_score
        min_ratio = p.bbs_min_score_ratio if min_ratio is None else min_ratio
        points = subsample_scan(points_base, p.bbs_scan_voxel, p.bbs_max_points)
        if len(points) == 0:
            raise UserError("scan: no finite point to match against the map")
        reach = float(np.max(np.hypot(points[:, 0], points[:, 1])))
        if math.ceil(reach / self.pyramid.resolution) + 2 + 2 ** (p.bbs_depth + 1) > self.pyramid.pad:
            self.pyramid = self._build(reach)
        step = p.bbs_angular_step if p.bbs_angular_step > 0.0 else angular_step_for(points, self.pyramid.resolution)
        poses = self._pose_grid(points, center, window_linear, window_angular, step)
        search = TreeSearch(self.pyramid, poses, len(points))
        found = search.run(top_k, min_score, min_ratio, p.bbs_separation_distance, p.bbs_separation_angle)
        ia, iy, ix, raw = found
        res = self.pyramid.resolution
        local = np.stack([poses.corner[0] + ix * res, poses.corner[1] + iy * res, poses.yaws[ia]], axis=-1)
        return MatchResult(
            poses=compose(self.grid.origin, local).reshape(-1, 3),
            scores=raw / float(len(points) * SCORE_MAX),
            points_used=len(points),
            angular_step=poses.step,
            yaw_count=len(poses.yaws),
            nodes_evaluated=search.nodes_evaluated,
            leaves_above_threshold=len(search.leaves),
            final_threshold=search.threshold_raw / float(len(points) * SCORE_MAX),
            search_time_s=time.perf_counter() - start,
        )

    def _pose_grid(self, points, center, window_linear, window_angular, step) -> PoseGrid:
        pyr = self.pyramid
        res = pyr.resolution
        local_center = np.zeros(3) if center is None else between(self.grid.origin, np.asarray(center, dtype=float))
        if center is None or window_linear <= 0.0:
            corner = np.array([0.5 * res, 0.5 * res])  # cell centres of the whole map
            ny, nx = pyr.map_shape
        else:
            half = int(math.floor(window_linear / res + 1e-9))
            corner = local_center[:2] - half * res
            nx = ny = 2 * half + 1
        full_circle = window_angular >= math.pi
        if full_circle:
            count = math.ceil(2.0 * math.pi / step - 1e-9)
            step, first = 2.0 * math.pi / count, 0
        else:
            first = -math.ceil(window_angular / step - 1e-9)
            count = 1 - 2 * first
        depth = min(self.params.bbs_depth, max(0, math.ceil(math.log2(max(nx, ny)))))
        reach_cells = float(np.max(np.hypot(points[:, 0], points[:, 1]))) / res
        group, radius = yaw_groups(depth, reach_cells * step)
        # Yaw groups of the upper levels may run past the last yaw: rasterise that margin too.
        steps = np.arange(first, first + count + group[-1])
        extended = local_center[2] + steps * step
        c, s = np.cos(extended)[:, None], np.sin(extended)[:, None]
        qx = c * points[:, 0] - s * points[:, 1] + corner[0]
        qy = s * points[:, 0] + c * points[:, 1] + corner[1]
        return PoseGrid(
            yaws=extended[:count],
            step=step,
            full_circle=full_circle,
            corner=corner,
            nx=int(nx),
            ny=int(ny),
            pose_row=int(math.floor(corner[1] / res)) + pyr.pad,
            pose_col=int(math.floor(corner[0] / res)) + pyr.pad,
            point_rows=np.floor(qy / res).astype(np.int64) + pyr.pad,
            point_cols=np.floor(qx / res).astype(np.int64) + pyr.pad,
            group=group,
            radius=radius,
        )

"""Branch-and-bound scan matching over (x, y, yaw): the exact best poses of a scan in a map.

After Olson 2009 ("Real-time correlative scan matching") and Hess et al. 2016 (Cartographer, "Real-time
loop closure in 2D LIDAR SLAM", sec. V). The finest grid of poses is: yaws `yaw0 + k * step` (step from
Hess eq. 7 unless given), positions `(x0 + ix * r, y0 + iy * r)` in the map's grid frame (r the map
resolution). A pose's score is the sum of the likelihood field over the cells of its scan points, where a
point's cell is `floor((R(yaw) p + (x0, y0)) / r) + (iy, ix)`: the rotated scan is rasterised once per
yaw and translations are integer cell offsets (Hess sec. V-A), so the score of a block of 2^h x 2^h
translations is bounded from above, exactly, by the same sum on the level-h max-pooled grid (eq. 14).

Instead of one best-first queue (a Python heap of millions of nodes), the tree is cut level by level
against a falling threshold T: every node whose bound is >= T is expanded, all children of all such
nodes at once (nodes x points integer lookups), and nodes below T wait until T falls past them. After a
round, every leaf scoring >= T is known, which is enough to pick, best first, the local maxima that are
separated from better ones (Hess's best-first search gives the same answer, one node at a time). T falls
until K candidates are found or it reaches the minimum score, so the first candidate is the true maximum
of the score on the finest grid.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import between, compose
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.relocalization.candidates import LeafTable, pick_candidates
from prism_loc.relocalization.likelihood_pyramid import SCORE_MAX, LikelihoodPyramid
from prism_loc.relocalization.params import RelocalizationParams

_THRESHOLD_STEP = 0.05  # mean per-point score the threshold falls per round: few rounds, few surplus leaves
_LOOKUP_CHUNK = 1 << 21  # (nodes x points) elements per batch, ~16 MB of int64 indices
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


@dataclass
class _PoseGrid:
    """The finest grid of poses of one search and the rasterised scan at each of its yaws."""

    yaws: np.ndarray  # (A,) grid-frame yaws
    full_circle: bool
    corner: np.ndarray  # (2,) grid-frame x, y of offset (0, 0)
    nx: int
    ny: int
    pose_row: int  # padded-frame cell of the pose at offset (0, 0)
    pose_col: int
    point_rows: np.ndarray  # (A, M) padded-frame rows of the points at offset (0, 0)
    point_cols: np.ndarray  # (A, M)
    point_flat: np.ndarray  # (A, M) flat padded-frame index, valid when `inside`
    inside: bool  # every point of every pose of the grid lands inside the padded frame: no clipping


class BranchAndBoundMatcher:
    """Exact global (or windowed) scan matching on one map; the pyramid is built once here."""

    def __init__(self, params: RelocalizationParams, grid: OccupancyGrid, reach: float = 0.0) -> None:
        """`reach` (m): the scan range to prepare for; the pyramid grows on demand when a scan reaches further."""
        self.params = params
        self.grid = grid
        self.pyramid = self._build(reach)

    def _build(self, reach: float) -> LikelihoodPyramid:
        p = self.params
        reach = _REACH_STEP * math.ceil(reach / _REACH_STEP)
        return LikelihoodPyramid.build(self.grid, p.bbs_depth, p.bbs_likelihood_std, p.bbs_require_free, reach)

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
        if math.ceil(reach / self.pyramid.resolution) + 2 > self.pyramid.pad:
            self.pyramid = self._build(reach)
        step = p.bbs_angular_step if p.bbs_angular_step > 0.0 else angular_step_for(points, self.pyramid.resolution)
        poses = self._pose_grid(points, center, window_linear, window_angular, step)
        search = _Search(self.pyramid, poses, len(points))
        found = search.run(top_k, min_score, min_ratio, p.bbs_separation_distance, p.bbs_separation_angle)
        ia, iy, ix, raw = found
        res = self.pyramid.resolution
        local = np.stack([poses.corner[0] + ix * res, poses.corner[1] + iy * res, poses.yaws[ia]], axis=-1)
        return MatchResult(
            poses=compose(self.grid.origin, local).reshape(-1, 3),
            scores=raw / float(len(points) * SCORE_MAX),
            points_used=len(points),
            angular_step=float(poses.yaws[1] - poses.yaws[0]) if len(poses.yaws) > 1 else step,
            yaw_count=len(poses.yaws),
            nodes_evaluated=search.nodes_evaluated,
            leaves_above_threshold=len(search.leaves),
            final_threshold=search.threshold_raw / float(len(points) * SCORE_MAX),
            search_time_s=time.perf_counter() - start,
        )

    def _pose_grid(self, points, center, window_linear, window_angular, step) -> _PoseGrid:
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
        if window_angular >= math.pi:
            count = math.ceil(2.0 * math.pi / step - 1e-9)
            yaws = local_center[2] + np.arange(count) * (2.0 * math.pi / count)
        else:
            half_count = math.ceil(window_angular / step - 1e-9)
            yaws = local_center[2] + np.arange(-half_count, half_count + 1) * step
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        qx = c * points[:, 0] - s * points[:, 1] + corner[0]
        qy = s * points[:, 0] + c * points[:, 1] + corner[1]
        rows = np.floor(qy / res).astype(np.int64) + pyr.pad
        cols = np.floor(qx / res).astype(np.int64) + pyr.pad
        height, width = pyr.padded_shape
        inside = rows.min() >= 0 and rows.max() + ny - 1 < height and cols.min() >= 0 and cols.max() + nx - 1 < width
        return _PoseGrid(
            yaws=yaws,
            full_circle=window_angular >= math.pi,
            corner=corner,
            nx=int(nx),
            ny=int(ny),
            pose_row=int(math.floor(corner[1] / res)) + pyr.pad,
            pose_col=int(math.floor(corner[0] / res)) + pyr.pad,
            point_rows=rows,
            point_cols=cols,
            point_flat=(rows * width + cols).astype(np.int32 if height * width < 2**31 else np.int64),
            inside=bool(inside),
        )


@dataclass
class _Nodes:
    """Nodes of one tree level: yaw index, row and column offsets of the block's corner, and their bound."""

    ia: np.ndarray
    iy: np.ndarray
    ix: np.ndarray
    bound: np.ndarray  # int64, sum of the level's block maxima over the points

    def take(self, mask: np.ndarray) -> _Nodes:
        return _Nodes(self.ia[mask], self.iy[mask], self.ix[mask], self.bound[mask])

    @staticmethod
    def join(a: _Nodes, b: _Nodes) -> _Nodes:
        return _Nodes(*(np.concatenate([getattr(a, k), getattr(b, k)]) for k in ("ia", "iy", "ix", "bound")))


class _Search:
    """One branch-and-bound search with a falling threshold (see the module docstring)."""

    def __init__(self, pyramid: LikelihoodPyramid, poses: _PoseGrid, point_count: int) -> None:
        self.pyramid = pyramid
        self.poses = poses
        self.full_raw = point_count * SCORE_MAX
        self.depth = min(pyramid.depth, max(0, math.ceil(math.log2(max(poses.nx, poses.ny)))))
        self.nodes_evaluated = 0
        self.leaves = LeafTable(len(poses.yaws), poses.ny, poses.nx, poses.full_circle)
        self.threshold_raw = self.full_raw

    def run(self, top_k: int, min_score: float, min_ratio: float, separation_distance: float, separation_angle: float):
        """(ia, iy, ix, raw score) of the accepted candidates, best first."""
        size = 2**self.depth
        ia, iy, ix = np.meshgrid(
            np.arange(len(self.poses.yaws)),
            np.arange(0, self.poses.ny, size),
            np.arange(0, self.poses.nx, size),
            indexing="ij",
        )
        top = self._evaluate(self.depth, ia.ravel(), iy.ravel(), ix.ravel())
        min_raw = math.ceil(min_score * self.full_raw)
        waiting = {h: self._empty() for h in range(self.depth + 1)}
        waiting[self.depth] = top.take(top.bound >= min_raw)
        threshold = float(top.bound.max(initial=0)) / self.full_raw if len(top.bound) else 0.0
        accepted: list[tuple[int, int, int, int]] = []
        res = self.pyramid.resolution
        while True:
            threshold -= _THRESHOLD_STEP
            self.threshold_raw = max(min_raw, math.ceil(threshold * self.full_raw))
            leaves = self._descend(waiting, self.threshold_raw, min_raw)
            new_rank = self.leaves.add(leaves.ia, leaves.iy, leaves.ix, leaves.bound)
            accepted = pick_candidates(
                self.leaves, new_rank, accepted, top_k, separation_distance / res, separation_angle, self.poses.yaws
            )
            if accepted:  # the first candidate is the maximum: the ratio floor is final from here on
                min_raw = max(min_raw, math.ceil(min_ratio * accepted[0][3]))
                accepted = [c for c in accepted if c[3] >= min_raw]
            if len(accepted) >= top_k or self.threshold_raw <= min_raw:
                break
        found = np.array(accepted, dtype=np.int64).reshape(-1, 4)
        return found[:, 0], found[:, 1], found[:, 2], found[:, 3]

    def _descend(self, waiting: dict[int, _Nodes], threshold_raw: int, min_raw: int) -> _Nodes:
        """Expand every node with bound >= threshold down to the leaves; park the others (>= min_raw)."""
        ready = self._empty()
        for h in range(self.depth, -1, -1):
            parked = waiting[h]
            go = parked.bound >= threshold_raw
            ready = _Nodes.join(ready, parked.take(go))
            waiting[h] = parked.take(~go)
            if h == 0:
                return ready
            children = self._children(ready, h)
            go = children.bound >= threshold_raw
            waiting[h - 1] = _Nodes.join(waiting[h - 1], children.take(~go & (children.bound >= min_raw)))
            ready = children.take(go)
        return ready

    def _children(self, nodes: _Nodes, level: int) -> _Nodes:
        half = 2 ** (level - 1)
        dy = np.array([0, 0, half, half])
        dx = np.array([0, half, 0, half])
        ia = np.repeat(nodes.ia, 4)
        iy = (nodes.iy[:, None] + dy).ravel()
        ix = (nodes.ix[:, None] + dx).ravel()
        inside = (iy < self.poses.ny) & (ix < self.poses.nx)
        return self._evaluate(level - 1, ia[inside], iy[inside], ix[inside])

    def _evaluate(self, level: int, ia: np.ndarray, iy: np.ndarray, ix: np.ndarray) -> _Nodes:
        """Nodes of `level` holding an allowed pose, with their exact upper bound (the score at level 0)."""
        pyr, poses = self.pyramid, self.poses
        allowed = pyr.lookup(level, poses.pose_row + iy, poses.pose_col + ix, table="valid")
        ia, iy, ix = ia[allowed], iy[allowed], ix[allowed]
        bound = np.empty(len(ia), dtype=np.int64)
        rows_per_chunk = max(1, _LOOKUP_CHUNK // poses.point_rows.shape[1])
        width = pyr.padded_shape[1]
        for s in range(0, len(ia), rows_per_chunk):
            chunk = slice(s, s + rows_per_chunk)
            if poses.inside:
                flat = poses.point_flat[ia[chunk]]
                flat += (iy[chunk] * width + ix[chunk]).astype(flat.dtype)[:, None]
                values = pyr.lookup_flat(level, flat)
            else:
                rows = poses.point_rows[ia[chunk]] + iy[chunk, None]
                cols = poses.point_cols[ia[chunk]] + ix[chunk, None]
                values = pyr.lookup(level, rows, cols)
            bound[chunk] = values.sum(axis=1, dtype=np.int64)
        self.nodes_evaluated += len(ia)
        return _Nodes(ia, iy, ix, bound)

    @staticmethod
    def _empty() -> _Nodes:
        empty = np.zeros(0, dtype=np.int64)
        return _Nodes(empty, empty, empty, empty)

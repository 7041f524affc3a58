"""Branch-and-bound scan matching over (x, y, yaw): the exact best poses of a scan in a map.

After Olson 2009 ("Real-time correlative scan matching") and Hess et al. 2016 (Cartographer, "Real-time
loop closure in 2D LIDAR SLAM", sec. V). The finest grid of poses is: yaws `yaw0 + k * step` (step from
Hess eq. 7 unless given), positions `(x0 + ix * r, y0 + iy * r)` in the map's grid frame (r the map
resolution). A pose's score is the sum of the likelihood field over the cells of its scan points, where a
point's cell is `floor((R(yaw) p + (x0, y0)) / r) + (iy, ix)`: the rotated scan is rasterised once per
yaw and translations are integer cell offsets (Hess sec. V-A), so the score of a block of 2^h x 2^h
translations is bounded from above, exactly, by the same sum on the block-maximum table (eq. 14).

Two departures from Hess, both keeping the bounds exact:
- A node of the upper levels also spans several consecutive yaws (`yaw_groups`): Cartographer grows one
  tree per yaw, and a whole-map search then spends most of its time on top levels whose bounds prune
  nothing. Spanning yaws costs a few cells of slack in the block size and cuts the nodes 7x on 100 m maps.
- Instead of a best-first queue (a Python heap of millions of nodes), the tree is cut level by level
  against a falling threshold T: every node whose bound is >= T is expanded, all children of all such
  nodes at once (points x nodes integer lookups), and nodes below T wait until T falls past them. After a
  round every leaf scoring >= T is known, which is enough to pick, best first, the local maxima that are
  separated from better ones (what best-first search gives, one node at a time). T falls until K
  candidates are found or it reaches the minimum score, so the first candidate is the true maximum of the
  score on the finest grid.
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

_THRESHOLD_STEP = 0.02  # mean per-point score the threshold falls per round: few rounds, few surplus leaves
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

    yaws: np.ndarray  # (A,) grid-frame yaws of the leaves
    step: float  # rad between consecutive yaws
    full_circle: bool
    corner: np.ndarray  # (2,) grid-frame x, y of offset (0, 0)
    nx: int
    ny: int
    pose_row: int  # padded-frame cell of the pose at offset (0, 0)
    pose_col: int
    point_rows: np.ndarray  # (A + G_depth, M) padded-frame rows of the points at offset (0, 0), yaws continued past A
    point_cols: np.ndarray  # (A + G_depth, M)
    group: tuple[int, ...]  # yaws per node at each tree level (see yaw_groups)
    radius: tuple[int, ...]  # cells of rasterisation slack at each tree level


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
        search = _Search(self.pyramid, poses, len(points))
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
        return _PoseGrid(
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


def yaw_groups(depth: int, cells_per_step: float) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Per tree level h = 0..depth: yaws per node G_h and the rasterisation slack r_h (cells) it costs.

    A node of level h spans 2^h x 2^h translations and G_h consecutive yaws. Its points are rasterised at the
    group's middle yaw; turning by up to G_h / 2 steps moves a point at d cells from the sensor by at most
    d * G_h / 2 * step cells, so its cell moves by at most r_h = ceil(that) in x and y, and the node's
    score is bounded by the block maximum over 2^h + 2 r_h cells. G_h is the largest power of two keeping
    r_h <= 2^h / 4, so the upper levels hold far fewer nodes (Cartographer keeps one tree per yaw and
    spends most of a global search on the loose top levels) at a modest loss of tightness; G_0 = 1.
    """
    group, radius = [], []
    for h in range(depth + 1):
        allowed = 2 ** (h - 1) / max(cells_per_step, 1e-12)  # G such that cells_per_step * G / 2 <= 2^h / 4
        g = 2 ** max(0, math.floor(math.log2(allowed))) if h > 0 and allowed >= 2 else 1
        g = min(g, 2 * group[-1]) if group else 1
        group.append(g)
        radius.append(math.ceil(cells_per_step * (g // 2) + 1e-6) if g > 1 else 0)
    return tuple(group), tuple(radius)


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
        self.depth = len(poses.group) - 1
        self.nodes_evaluated = 0
        self.leaves = LeafTable(len(poses.yaws), poses.ny, poses.nx, poses.full_circle)
        self.threshold_raw = self.full_raw
        height, width = pyramid.padded_shape
        slack = max(poses.radius)
        rows, cols = poses.point_rows, poses.point_cols
        # Fast path: no lookup of this search can leave the frame, so no clipping (see likelihood_pyramid).
        self.inside = bool(
            rows.min() - slack >= 0
            and rows.max() + poses.ny - 1 < height
            and cols.min() - slack >= 0
            and cols.max() + poses.nx - 1 < width
        )
        index_type = np.int32 if height * width < 2**31 else np.int64
        self.flat_t = np.ascontiguousarray((rows * width + cols).T).astype(index_type)  # (M, A + G_depth)

    def run(self, top_k: int, min_score: float, min_ratio: float, separation_distance: float, separation_angle: float):
        """(ia, iy, ix, raw score) of the accepted candidates, best first."""
        size = 2**self.depth
        ia, iy, ix = np.meshgrid(
            np.arange(0, len(self.poses.yaws), self.poses.group[self.depth]),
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
        """Split each block into its four quarters and, where the next level has smaller yaw groups, its yaws in two."""
        half = 2 ** (level - 1)
        child_group = self.poses.group[level - 1]
        splits = self.poses.group[level] // child_group  # 1 or 2
        da = np.repeat(np.arange(splits) * child_group, 4)
        dy = np.tile([0, 0, half, half], splits)
        dx = np.tile([0, half, 0, half], splits)
        ia = (nodes.ia[:, None] + da).ravel()
        iy = (nodes.iy[:, None] + dy).ravel()
        ix = (nodes.ix[:, None] + dx).ravel()
        inside = (ia < len(self.poses.yaws)) & (iy < self.poses.ny) & (ix < self.poses.nx)
        return self._evaluate(level - 1, ia[inside], iy[inside], ix[inside])

    def _evaluate(self, level: int, ia: np.ndarray, iy: np.ndarray, ix: np.ndarray) -> _Nodes:
        """Nodes of `level` holding an allowed pose, with an upper bound of their leaves' scores (exact at level 0)."""
        pyr, poses = self.pyramid, self.poses
        size = 2**level
        allowed = pyr.lookup(pyr.valid(size), poses.pose_row + iy, poses.pose_col + ix)
        ia, iy, ix = ia[allowed], iy[allowed], ix[allowed]
        radius = poses.radius[level]
        table = pyr.scores(size + 2 * radius)
        middle = ia + poses.group[level] // 2  # the yaw the group's points are rasterised at
        bound = np.empty(len(ia), dtype=np.int64)
        rows_per_chunk = max(1, _LOOKUP_CHUNK // poses.point_rows.shape[1])
        width = pyr.padded_shape[1]
        for s in range(0, len(ia), rows_per_chunk):
            chunk = slice(s, s + rows_per_chunk)
            # (points, nodes) order: for one point, consecutive nodes (same yaws, neighbouring blocks) read
            # neighbouring cells, so the gather streams through the table rather than jumping about it.
            if self.inside:
                flat = self.flat_t[:, middle[chunk]]
                flat += ((iy[chunk] - radius) * width + ix[chunk] - radius).astype(flat.dtype)
                values = table.ravel()[flat]
            else:
                rows = poses.point_rows.T[:, middle[chunk]] + (iy[chunk] - radius)
                cols = poses.point_cols.T[:, middle[chunk]] + (ix[chunk] - radius)
                values = pyr.lookup(table, rows, cols)
            bound[chunk] = values.sum(axis=0, dtype=np.int64)
        self.nodes_evaluated += len(ia)
        return _Nodes(ia, iy, ix, bound)

    @staticmethod
    def _empty() -> _Nodes:
        empty = np.zeros(0, dtype=np.int64)
        return _Nodes(empty, empty, empty, empty)

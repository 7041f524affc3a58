"""The branch-and-bound tree over (yaw, y, x) of one search, with exact bounds (see bbs.py for the grid).

Two departures from Hess et al. 2016 (sec. V), both keeping the bounds exact:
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
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from prism_loc.numba_switch import NumbaSwitch
from prism_loc.relocalization.candidates import LeafTable, pick_candidates
from prism_loc.relocalization.likelihood_pyramid import SCORE_MAX, LikelihoodPyramid

_switch = NumbaSwitch("prism_loc.relocalization.bound_numba")
# use_numba(True): the nodes' bounds summed by the numba kernel (the default); False: by the numpy reference
use_numba = _switch.use


def numba_kernels() -> ModuleType | None:
    """The `bound_numba` module, or None when use_numba(False) is set or numba is not installed."""
    return _switch.kernels()


_THRESHOLD_STEP = 0.04  # mean per-point score the threshold falls per round: few rounds, few surplus leaves
_LOOKUP_CHUNK = 1 << 21  # (points x nodes) elements per batch, ~8 MB of int32 indices


@dataclass
class PoseGrid:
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


class TreeSearch:
    """One branch-and-bound search with a falling threshold (see the module docstring)."""

    def __init__(self, pyramid: LikelihoodPyramid, poses: PoseGrid, point_count: int) -> None:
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
        flat = (rows * width + cols).astype(index_type)  # (A + G_depth, M): the numba kernel reads a yaw's row
        self.flat = np.ascontiguousarray(flat)
        self.flat_t = np.ascontiguousarray(flat.T)  # (M, A + G_depth): numpy's (points, nodes) gather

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
        kernels = numba_kernels() if self.inside else None
        # The kernel needs no temporary: one chunk of every node. numpy's (points, nodes) block is cut to ~8 MB.
        chunked = max(1, _LOOKUP_CHUNK // poses.point_rows.shape[1])
        rows_per_chunk = max(1, len(ia)) if kernels is not None else chunked
        width = pyr.padded_shape[1]
        for s in range(0, len(ia), rows_per_chunk):
            chunk = slice(s, s + rows_per_chunk)
            # (points, nodes) order: for one point, consecutive nodes (same yaws, neighbouring blocks) read
            # neighbouring cells, so the gather streams through the table rather than jumping about it.
            if kernels is not None:
                offset = (iy[chunk] - radius) * width + ix[chunk] - radius
                bound[chunk] = kernels.node_bounds(table.ravel(), self.flat, middle[chunk], offset)
                continue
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

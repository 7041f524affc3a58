"""Top-K distinct candidates from the leaves of a branch-and-bound search.

A candidate is a local maximum of the score on the finest (x, y, yaw) grid, i.e. no grid neighbour
(8 in the plane times 3 yaws) scores higher, that is not within `separation` of a better candidate
(greedy non-maximum suppression, best first). Two poses are "the same" when they are closer than the
separation distance AND closer than the separation angle: a pose turned by pi in a symmetric room is
another hypothesis.

This only needs the leaves scoring >= T: a neighbour that beats a leaf scoring >= T scores >= T itself,
so it is in the table, and a candidate is only suppressed by better ones, which came earlier.
"""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import wrap_angle

_NEIGHBOURS = np.array(
    [(da, dy, dx) for da in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (da, dy, dx) != (0, 0, 0)]
)  # (26, 3) yaw, row, column steps


class LeafTable:
    """Every leaf scoring >= the current threshold, in rank order (score falling, then yaw, row, column)."""

    def __init__(self, yaw_count: int, ny: int, nx: int, full_circle: bool) -> None:
        self.shape = (yaw_count, ny, nx)
        self.full_circle = full_circle
        empty = np.zeros(0, dtype=np.int64)
        self.ia, self.iy, self.ix, self.score = empty, empty, empty, empty
        self._sorted_keys, self._key_scores = empty, empty

    def __len__(self) -> int:
        return len(self.score)

    def _key(self, ia: np.ndarray, iy: np.ndarray, ix: np.ndarray) -> np.ndarray:
        _, ny, nx = self.shape
        return (ia.astype(np.int64) * ny + iy) * nx + ix

    def add(self, ia: np.ndarray, iy: np.ndarray, ix: np.ndarray, score: np.ndarray) -> int:
        """Append leaves that all score below the ones already held; returns the rank of the first new one."""
        order = np.lexsort((ix, iy, ia, -score))
        first_new = len(self.score)
        self.ia = np.concatenate([self.ia, ia[order]])
        self.iy = np.concatenate([self.iy, iy[order]])
        self.ix = np.concatenate([self.ix, ix[order]])
        self.score = np.concatenate([self.score, score[order]])
        keys = self._key(self.ia, self.iy, self.ix)
        by_key = np.argsort(keys, kind="stable")
        self._sorted_keys, self._key_scores = keys[by_key], self.score[by_key]
        return first_new

    def is_local_max(self, ranks: np.ndarray) -> np.ndarray:
        """(L,) bool: no grid neighbour of the leaves at `ranks` scores strictly higher."""
        yaw_count, ny, nx = self.shape
        ia = self.ia[ranks, None] + _NEIGHBOURS[:, 0]
        iy = self.iy[ranks, None] + _NEIGHBOURS[:, 1]
        ix = self.ix[ranks, None] + _NEIGHBOURS[:, 2]
        if self.full_circle:
            ia = ia % yaw_count
        on_grid = (ia >= 0) & (ia < yaw_count) & (iy >= 0) & (iy < ny) & (ix >= 0) & (ix < nx)
        keys = self._key(np.where(on_grid, ia, 0), iy, ix)
        at = np.minimum(np.searchsorted(self._sorted_keys, keys), len(self._sorted_keys) - 1)
        beaten = on_grid & (self._sorted_keys[at] == keys) & (self._key_scores[at] > self.score[ranks, None])
        return ~beaten.any(axis=1)


def pick_candidates(
    table: LeafTable,
    first_new: int,
    accepted: list[tuple[int, int, int, int]],
    top_k: int,
    separation_cells: float,
    separation_angle: float,
    yaws: np.ndarray,
) -> list[tuple[int, int, int, int]]:
    """`accepted` (ia, iy, ix, raw score) extended, best first, by the new leaves' separated local maxima."""
    accepted = list(accepted)
    ranks = np.arange(first_new, len(table))
    if len(accepted) >= top_k or len(ranks) == 0:
        return accepted
    ranks = ranks[table.is_local_max(ranks)]
    for rank in ranks:
        ia, iy, ix = int(table.ia[rank]), int(table.iy[rank]), int(table.ix[rank])
        if accepted:
            held = np.array(accepted, dtype=np.int64)
            near = np.hypot(held[:, 1] - iy, held[:, 2] - ix) < separation_cells
            turned = np.abs(wrap_angle(yaws[held[:, 0]] - yaws[ia])) < separation_angle
            if np.any(near & turned):
                continue
        accepted.append((ia, iy, ix, int(table.score[rank])))
        if len(accepted) >= top_k:
            break
    return accepted

"""Collision-free paths through a generated building: grid Dijkstra on a clearance map, then shortcuts.

The clearance of a cell is a lower bound on the distance from any point in it to any obstacle cell
(occupied or unknown), so a path kept above a clearance is safe for the whole robot footprint drawn
as a disc of that radius. Edges cost length * (1 + PREFER_CENTRE_M / clearance), which keeps paths in
the middle of corridors and doors rather than hugging the walls; the shortcut step then replaces runs
of grid cells by straight segments that stay at least as far from the walls as the run did.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from prism_loc.maps.occupancy import OccupancyGrid

STRIDE = 2  # plan on every 2nd cell (0.1 m nodes): 4x fewer nodes than the map
PREFER_CENTRE_M = 0.5  # m, weight of the wall-avoiding term in the edge cost
SNAP_M = 0.3  # m, how far a start or goal may be from the nearest planning node
SHORTCUT_CLEARANCE_M = 0.6  # m, a straight shortcut needs this much room, or as much as the run it replaces


def clearance_map(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) m: a lower bound on the distance from any point of a cell to any occupied or unknown cell.

    The Euclidean distance transform measures centre to centre; a point may sit half a cell diagonal
    from its own centre and the obstacle's border half a diagonal before the obstacle's centre.
    """
    obstacle = grid.occupied | grid.unknown
    centre_distance = ndimage.distance_transform_edt(~obstacle) * grid.resolution
    return np.maximum(centre_distance - np.sqrt(2.0) * grid.resolution, 0.0)


class Planner:
    """Shortest safe paths between world points of one grid, keeping `min_clearance` m from obstacles."""

    def __init__(self, grid: OccupancyGrid, min_clearance: float) -> None:
        self.grid = grid
        self.clearance = clearance_map(grid)
        self.min_clearance = min_clearance
        h, w = self.clearance.shape
        # A coarse node takes the worst clearance of the cells it stands for.
        coarse = self.clearance[: h - h % STRIDE, : w - w % STRIDE]
        coarse = coarse.reshape(h // STRIDE, STRIDE, w // STRIDE, STRIDE).min(axis=(1, 3))
        self.node_clearance = coarse
        self.shape = coarse.shape
        ok = coarse >= min_clearance
        rows, cols = np.nonzero(ok)
        index = -np.ones(coarse.shape, dtype=np.int64)
        index[rows, cols] = np.arange(rows.size)
        self.index, self.rows, self.cols = index, rows, cols
        src, dst, cost = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):  # 8-connected, each undirected edge once
            r2, c2 = rows + dr, cols + dc
            inside = (r2 >= 0) & (r2 < coarse.shape[0]) & (c2 >= 0) & (c2 < coarse.shape[1])
            a = np.flatnonzero(inside)
            b = index[r2[a], c2[a]]
            a, b = a[b >= 0], b[b >= 0]
            length = np.hypot(dr, dc) * STRIDE * grid.resolution
            worst = np.minimum(coarse[rows[a], cols[a]], coarse[rows[b], cols[b]])
            src.append(a)
            dst.append(b)
            cost.append(length * (1.0 + PREFER_CENTRE_M / np.maximum(worst, 1e-3)))
        n = rows.size
        self.graph = coo_matrix(
            (np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
        ).tocsr()

    def _node(self, xy: np.ndarray) -> int:
        """The planning node of `xy`, or the nearest one within SNAP_M (a robot a few cm off its path may
        stand on a node just below the clearance); -1 when there is none."""
        r, c = self.grid.world_to_cell(np.asarray(xy, dtype=float)) // STRIDE
        if 0 <= r < self.shape[0] and 0 <= c < self.shape[1] and self.index[r, c] >= 0:
            return int(self.index[r, c])
        if self.rows.size == 0:
            return -1
        distance = np.hypot(self.rows - r, self.cols - c) * STRIDE * self.grid.resolution
        nearest = int(np.argmin(distance))
        return nearest if distance[nearest] <= SNAP_M else -1

    def _node_xy(self, nodes: np.ndarray) -> np.ndarray:
        rc = np.stack([self.rows[nodes], self.cols[nodes]], axis=-1) * STRIDE + (STRIDE - 1) / 2.0
        return self.grid.cell_to_world(rc)

    def reachable(self, xy: np.ndarray) -> np.ndarray:
        """(H, W) bool over the map: cells whose planning node can be reached from `xy`."""
        start = self._node(xy)
        if start < 0:
            return np.zeros(self.grid.data.shape, dtype=bool)
        dist = dijkstra(self.graph, directed=False, indices=start)
        coarse = np.zeros(self.shape, dtype=bool)
        coarse[self.rows, self.cols] = np.isfinite(dist)
        full = np.zeros(self.grid.data.shape, dtype=bool)
        full[: self.shape[0] * STRIDE, : self.shape[1] * STRIDE] = np.repeat(np.repeat(coarse, STRIDE, 0), STRIDE, 1)
        return full

    def path(self, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
        """(K, 2) waypoints from start to goal (both included), or None when the goal cannot be reached."""
        start, goal = self._node(start_xy), self._node(goal_xy)
        if start < 0 or goal < 0:
            return None
        _dist, pred = dijkstra(self.graph, directed=False, indices=start, return_predecessors=True)
        if goal != start and pred[goal] < 0:
            return None
        nodes = [goal]
        while nodes[-1] != start:  # walking back along the tree: once per path node, not per cell
            nodes.append(int(pred[nodes[-1]]))
        cells = self._node_xy(np.array(nodes[::-1]))
        points = np.vstack([np.asarray(start_xy, float)[None], cells, np.asarray(goal_xy, float)[None]])
        return self._shortcut(points)

    def _segment_clearance(self, a: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(J,) minimum clearance along the segments from `a` (2,) to each of `ends` (J, 2)."""
        steps = int(np.ceil(np.max(np.linalg.norm(ends - a, axis=1)) / (0.5 * self.grid.resolution))) + 2
        f = np.linspace(0.0, 1.0, steps)
        pts = a + (ends - a)[:, None, :] * f[None, :, None]  # (J, steps, 2)
        rc = self.grid.world_to_cell(pts)
        inside = self.grid.contains(rc)
        rc = np.clip(rc, 0, np.array(self.clearance.shape) - 1)
        values = np.where(inside, self.clearance[rc[..., 0], rc[..., 1]], 0.0)
        return values.min(axis=1)

    def _shortcut(self, points: np.ndarray) -> np.ndarray:
        rc = np.clip(self.grid.world_to_cell(points), 0, np.array(self.clearance.shape) - 1)
        along = self.clearance[rc[:, 0], rc[:, 1]]
        kept = [0]
        i = 0
        while i < len(points) - 1:  # once per kept vertex
            ends = points[i + 1 :]
            need = np.minimum(SHORTCUT_CLEARANCE_M, np.minimum.accumulate(along[i + 1 :]))
            need = np.minimum(need, along[i])
            ok = self._segment_clearance(points[i], ends) >= need - 1e-9
            ok[0] = True  # the next vertex is always reachable along the grid path
            i = i + 1 + int(np.flatnonzero(ok)[-1])
            kept.append(i)
        return points[kept]

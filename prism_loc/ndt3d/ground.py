"""The ground under a planar particle: height and attitude from a grid of planes fitted to the map's lowest points.

NDT-MCL tracks x, y, yaw (Saarinen et al. IROS 2013); the other three degrees of freedom of a ground robot follow
from where it stands. Each `cell_size` cell of the map's x-y footprint keeps the points near its lowest ones (within
`band` of the cell's `percentile`-th lowest z, so a stray point below the floor does not set it, and walls,
furniture and ceilings above it do not count), fits the plane z = c + a dx + b dy to them by least squares (dx, dy
from the cell centre), drops the points more than `inlier` from it and fits again. Cells without points (under a
solid ramp, outside the scanned area) take the plane of their fitted neighbours, evaluated at their own centre, ring
after ring. Single-storey maps only: a floor above another is not told apart.

The attitude of a base frame resting on a plane with unit normal n at heading yaw (ROS "rpy", R = Rz Ry Rx): the
normal in the yawed frame is Rz(-yaw) n = (sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)) (R's third
column), so pitch = atan2(n_h.x, n_h.z) and roll = atan2(-n_h.y, hypot(n_h.x, n_h.z)). Facing up a slope the nose
is up and the pitch negative (REP-103: positive pitch about +y turns +x down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.errors import UserError
from prism_loc.numba_switch import NumbaSwitch

RIDGE = 1e-6  # slope regularisation, times n cell_size^2: a cell of one point or one line of points stays flat
OBSTACLE_BAND = (0.3, 1.5)  # m above the ground: map points there make a cell untraversable for random particles
_switch = NumbaSwitch("prism_loc.ndt3d.ground_numba")
# use_numba(True): height_at by ground_numba's one-pass kernel, the same doubles (the default); False: numpy's
use_numba = _switch.use


@dataclass(frozen=True)
class GroundGrid:
    """Planes z = height + slope . (xy - centre) per cell; row = y index, column = x index."""

    origin: np.ndarray  # (2,) m, x y of the corner of cell (0, 0)
    cell_size: float  # m
    height: np.ndarray  # (H, W) m, ground z at each cell centre
    slope: np.ndarray  # (H, W, 2) dz/dx, dz/dy
    measured: np.ndarray  # (H, W) bool: fitted to map points (else filled from neighbours)
    traversable: np.ndarray  # (H, W) bool: measured, and no map point 0.3-1.5 m above the ground

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        cell_size: float,
        band: float = 0.15,
        percentile: float = 5.0,
        inlier: float = 0.05,
    ) -> GroundGrid:
        """The ground grid of map points (N, 3) m; band, inlier in m, percentile in %."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            raise UserError("ndt3d: the point-cloud map has no finite points to find the ground in")
        if not cell_size > 0.0:
            raise UserError(f"ground_cell_size: {cell_size} must be > 0 m")
        origin = np.floor(pts[:, :2].min(axis=0) / cell_size) * cell_size
        ij = np.floor((pts[:, :2] - origin) / cell_size).astype(np.int64)  # (N, 2) column x, row y
        width, height = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
        cell = ij[:, 1] * width + ij[:, 0]
        count = height * width
        # the percentile-th lowest z of each cell: sort by (cell, z) once
        order = np.lexsort((pts[:, 2], cell))
        counts = np.bincount(cell, minlength=count)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        pick = starts + np.floor(percentile / 100.0 * np.maximum(counts - 1, 0)).astype(np.int64)
        z_ref = np.full(count, np.inf)
        has = counts > 0
        z_ref[has] = pts[order[pick[has]], 2]
        centre = origin + (np.stack(np.divmod(np.arange(count), width)[::-1], axis=1) + 0.5) * cell_size
        d = pts[:, :2] - centre[cell]
        keep = pts[:, 2] <= z_ref[cell] + band
        plane = _fit_planes(d[keep], pts[keep, 2], cell[keep], count, cell_size)
        residual = np.abs(pts[:, 2] - (plane[cell, 0] + np.einsum("ij,ij->i", d, plane[cell, 1:])))
        keep &= residual <= inlier
        plane = _fit_planes(d[keep], pts[keep, 2], cell[keep], count, cell_size)
        measured = np.bincount(cell[keep], minlength=count) > 0
        plane = _fill_holes(plane.reshape(height, width, 3), measured.reshape(height, width), cell_size)
        flat = plane.reshape(-1, 3)
        above = pts[:, 2] - (flat[cell, 0] + np.einsum("ij,ij->i", d, flat[cell, 1:]))
        blocked = np.bincount(cell, (above > OBSTACLE_BAND[0]) & (above < OBSTACLE_BAND[1]), minlength=count) > 0
        measured = measured.reshape(height, width)
        return cls(
            origin=origin,
            cell_size=float(cell_size),
            height=plane[..., 0].copy(),
            slope=plane[..., 1:].copy(),
            measured=measured,
            traversable=measured & ~blocked.reshape(height, width),
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of the cells under (P, 2) points, clamped to the grid (outside: the edge cell's plane)."""
        ij = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.cell_size).astype(np.int64)
        rows = np.clip(ij[:, 1], 0, self.shape[0] - 1)
        cols = np.clip(ij[:, 0], 0, self.shape[1] - 1)
        return rows, cols

    def normals(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(P, 3) unit upward normals (-a, -b, 1) / norm of the cells' planes."""
        s = self.slope[rows, cols]
        n = np.column_stack([-s[:, 0], -s[:, 1], np.ones(len(s))])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def _plane_height(self, xy: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        centre = self.origin + (np.column_stack([cols, rows]) + 0.5) * self.cell_size
        return self.height[rows, cols] + np.einsum("ij,ij->i", xy - centre, self.slope[rows, cols])

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(P,) m, the ground's z under points xy (P, 2): their cells' planes."""
        return self._heights_and_cells(np.asarray(xy, dtype=float).reshape(-1, 2))[0]

    def _heights_and_cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z, rows, columns) of (P, 2) points: numba's `plane_heights` (the same doubles) or numpy's."""
        kernels = _switch.kernels()
        if kernels is not None and np.isfinite(xy).all():  # numpy's casts of NaN / inf cells are its own
            return kernels.plane_heights(np.ascontiguousarray(xy), self.origin, self.cell_size, self.height, self.slope)
        rows, cols = self.cell_of(xy)
        return self._plane_height(xy, rows, cols), rows, cols

    def ground_at(self, xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z (P,) m, roll (P,) rad, pitch (P,) rad) of a base resting on the ground at xy (P, 2) with heading
        yaw (P,) (see the module docstring for the angles)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        yaw = np.broadcast_to(np.asarray(yaw, dtype=float), (len(xy),))
        z, rows, cols = self._heights_and_cells(xy)
        n = self.normals(rows, cols)
        c, sn = np.cos(yaw), np.sin(yaw)
        hx = c * n[:, 0] + sn * n[:, 1]  # Rz(-yaw) n
        hy = -sn * n[:, 0] + c * n[:, 1]
        pitch = np.arctan2(hx, n[:, 2])
        roll = np.arctan2(-hy, np.hypot(hx, n[:, 2]))
        return z, roll, pitch


def _fit_planes(d: np.ndarray, z: np.ndarray, cell: np.ndarray, count: int, cell_size: float) -> np.ndarray:
    """(count, 3) (c, a, b) per cell: least squares z = c + a dx + b dy (ridge on a, b); NaN rows for empty cells."""
    dx, dy = d[:, 0], d[:, 1]
    s = {k: np.bincount(cell, v, minlength=count) for k, v in
         dict(n=np.ones_like(z), x=dx, y=dy, xx=dx * dx, xy=dx * dy, yy=dy * dy, z=z, xz=dx * z, yz=dy * z).items()}  # fmt: skip
    ridge = RIDGE * s["n"] * cell_size**2
    a = np.empty((count, 3, 3))
    a[:, 0] = np.stack([s["n"], s["x"], s["y"]], axis=1)
    a[:, 1] = np.stack([s["x"], s["xx"] + ridge, s["xy"]], axis=1)
    a[:, 2] = np.stack([s["y"], s["xy"], s["yy"] + ridge], axis=1)
    rhs = np.stack([s["z"], s["xz"], s["yz"]], axis=1)
    out = np.full((count, 3), np.nan)
    ok = s["n"] > 0
    out[ok] = np.linalg.solve(a[ok], rhs[ok][..., None])[..., 0]
    return out


def _fill_holes(plane: np.ndarray, known: np.ndarray, cell_size: float) -> np.ndarray:
    """Planes (H, W, 3) with every unknown cell given the mean of its known 8-neighbours' planes, each evaluated at
    the cell's centre (slopes averaged), ring by ring until none is left."""
    plane, known = plane.copy(), known.copy()
    h, w = known.shape
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    while not known.all():
        padded = np.pad(np.where(known[..., None], plane, 0.0), ((1, 1), (1, 1), (0, 0)))
        pk = np.pad(known, 1)
        total, n = np.zeros((h, w, 3)), np.zeros((h, w))
        for dr, dc in offsets:  # 8 shifted views of the grid, not a loop over cells
            nb = padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
            nk = pk[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
            # the neighbour's plane at this cell's centre, one cell to (-dc, -dr) of the neighbour's
            moved = nb[..., 0] - (dc * nb[..., 1] + dr * nb[..., 2]) * cell_size
            total += nk[..., None] * np.stack([moved, nb[..., 1], nb[..., 2]], axis=-1)
            n += nk
        new = ~known & (n > 0)
        plane[new] = total[new] / n[new][:, None]
        known |= new
    return plane


class GroundSampler:
    """A `RandomPoseSampler` (prism_loc.mcl.recovery): poses uniform over the traversable ground cells (or every
    measured cell when none is traversable), yaw uniform; for augmented MCL's random particles."""

    def __init__(self, ground: GroundGrid) -> None:
        self.ground = ground
        mask = ground.traversable if ground.traversable.any() else ground.measured
        self.cells = np.argwhere(mask)  # (F, 2) row, column

    def __call__(self, count: int, rng: np.random.Generator) -> np.ndarray:
        pick = self.cells[rng.integers(0, len(self.cells), count)]
        xy = self.ground.origin + (pick[:, ::-1] + rng.random((count, 2))) * self.ground.cell_size
        return np.column_stack([xy, rng.uniform(-np.pi, np.pi, count)])

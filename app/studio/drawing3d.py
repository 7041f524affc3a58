"""Pure-numpy geometry for the 3D layers: a unit icosphere, ellipsoids as instance transforms, display subsampling.

Like `drawing`, nothing here touches viser, so what the 3D layers send is checked in unit tests with numbers.
Conventions: viser quaternions are (w, x, y, z); backend quaternions (x, y, z, w); positions in m, map frame.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

# The map cloud is drawn with at most this many points: ~2.4 MB of float32 positions, once per map, which a
# laptop browser draws at full frame rate (a 10 M-point PCD map sent whole would not be).
MAX_DISPLAY_POINTS = 200_000
DISPLAY_SEED = 0  # the display subsample's generator seed: the same map shows the same points every time


def unit_icosphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float32 vertices on the unit sphere and (F, 3) uint32 faces, outward-wound.

    Each subdivision splits every triangle into four at its edge midpoints, pushed back onto the sphere:
    12 vertices / 20 faces, then 42 / 80, 162 / 320. Midpoints are shared between the two faces of an edge
    (one `np.unique` over the sorted edges), so the mesh stays closed and smooth-shaded.
    """
    t = (1.0 + 5.0**0.5) / 2.0  # the golden ratio: the 12 vertices of an icosahedron are (0, +-1, +-t) cycled
    vertices = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=np.float64,
    )  # fmt: skip
    faces = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]],
        dtype=np.int64,
    )  # fmt: skip
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)  # (3F, 2): ab, bc, ca
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = vertices[unique[:, 0]] + vertices[unique[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = (len(vertices) + inverse.reshape(-1)).reshape(-1, 3)  # midpoint index of ab, bc, ca per face
        a, b, c = faces.T
        faces = np.concatenate(
            [np.stack([a, m[:, 0], m[:, 2]], 1), np.stack([b, m[:, 1], m[:, 0]], 1),
             np.stack([c, m[:, 2], m[:, 1]], 1), m],
        )  # fmt: skip
        vertices = np.concatenate([vertices, mid])
    return vertices.astype(np.float32), faces.astype(np.uint32)


def wxyz_from_matrices(rotations: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) of rotation matrices (N, 3, 3), sign fixed to w >= 0.

    Shepperd's method (Shepperd 1978, "Quaternion from rotation matrix"): of the four ways to recover the
    quaternion take, per matrix, the one whose square root is largest, so no division by a near-zero number.
    """
    r = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    r00, r11, r22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2 (each minus 1 plus the trace terms), and the off-diagonal sums / differences.
    squares = np.stack([1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22], 1)
    d21, d02, d10 = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    s10, s02, s21 = r[:, 1, 0] + r[:, 0, 1], r[:, 0, 2] + r[:, 2, 0], r[:, 2, 1] + r[:, 1, 2]
    # Row k: 4 q_k * q for the choice k (w, x, y or z largest).
    candidates = np.stack(
        [np.stack([squares[:, 0], d21, d02, d10], 1), np.stack([d21, squares[:, 1], s10, s02], 1),
         np.stack([d02, s10, squares[:, 2], s21], 1), np.stack([d10, s02, s21, squares[:, 3]], 1)],
        axis=1,
    )  # fmt: skip
    best = np.argmax(squares, axis=1)
    q = candidates[np.arange(len(r)), best]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def wxyz_from_xyzw(quaternion: np.ndarray) -> np.ndarray:
    """viser's (w, x, y, z) from a backend's (x, y, z, w), normalised."""
    q = np.asarray(quaternion, dtype=np.float64).reshape(4)
    return np.array([q[3], q[0], q[1], q[2]]) / np.linalg.norm(q)


def ellipsoid_instances(covariances: np.ndarray, n_sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """(wxyzs (V, 4), scales (V, 3)) turning a unit sphere into each covariance's n-sigma ellipsoid.

    With C = U diag(l) U^T (`eigh`), x = U diag(n_sigma sqrt(l)) u maps the unit sphere onto the ellipsoid
    x^T C^-1 x = n_sigma^2: a per-axis scale, then the rotation U (its last axis flipped where det U = -1, which
    leaves the ellipsoid unchanged). Negative eigenvalues from round-off are clipped to 0 (a flat disc).
    """
    c = np.asarray(covariances, dtype=np.float64).reshape(-1, 3, 3)
    values, vectors = np.linalg.eigh(0.5 * (c + np.swapaxes(c, 1, 2)))
    det = np.einsum("ij,ij->i", np.cross(vectors[:, :, 0], vectors[:, :, 1]), vectors[:, :, 2])  # +-1
    vectors[:, :, 2] *= np.where(det < 0, -1.0, 1.0)[:, None]
    scales = n_sigma * np.sqrt(np.clip(values, 0.0, None))
    return wxyz_from_matrices(vectors), scales


def display_subsample(points: np.ndarray, max_points: int = MAX_DISPLAY_POINTS) -> np.ndarray:
    """(min(N, max_points),) ascending indices of the points to draw: all of them, or a fixed-seed sample.

    A sample, not a stride: a map stitched from scans keeps the scanner's ring order, and every k-th point can
    then land on the same ring of every scan. The seed is fixed, so a map always shows the same points.
    """
    n = len(points)
    if n <= max_points:
        return np.arange(n, dtype=np.int64)
    rng = np.random.default_rng(DISPLAY_SEED)
    return np.sort(rng.choice(n, size=max_points, replace=False)).astype(np.int64)


def content_key(*arrays: Any) -> tuple:
    """A key that changes when any array's shape, dtype or bytes change (blake2b of the bytes, ~1 GB/s).

    Drawables are compared by content, not `id`: a backend may refill the same array in place, and a freed
    array's id can be reused by the next one.
    """
    digest = hashlib.blake2b(digest_size=16)
    shapes = []
    for array in arrays:
        a = np.ascontiguousarray(array)
        shapes.append((a.shape, a.dtype.str))
        digest.update(memoryview(a).cast("B"))
    return tuple(shapes), digest.digest()


GROUND_ITERATIONS = 8  # fixed-point steps; a 20 % slope seen from 60 deg elevation converges to < 1 mm


def ground_height(ground: dict, xy: np.ndarray) -> np.ndarray:
    """Heights (P,) of a ground field drawable (`origin` (2,) m, `cell` m, `heights` (H, W), row 0 at the origin,
    NaN where unknown -> 0) at points xy (P, 2); outside the field the nearest edge cell's height."""
    heights = np.asarray(ground["heights"], dtype=np.float64)
    origin, cell = np.asarray(ground["origin"], dtype=np.float64), float(ground["cell"])
    ij = np.floor((np.atleast_2d(xy) - origin) / cell).astype(np.int64)
    cols = np.clip(ij[:, 0], 0, heights.shape[1] - 1)
    rows = np.clip(ij[:, 1], 0, heights.shape[0] - 1)
    return np.nan_to_num(heights[rows, cols], nan=0.0)


def projection_structure(
    occupancy: np.ndarray, origin: np.ndarray, resolution: float, ground: dict | None, lift: float
) -> np.ndarray:
    """(N, 3) float32 centres of a search projection's structure cells (value > 0 of (H, W) int8, row 0 at the
    `origin` (2,) m, `resolution` m cells) at the height of the ground field under each (`ground_height`; z = 0
    without one) plus `lift` m: on the ground's shape, so a raised yard's walls lie on the yard."""
    rows, cols = np.nonzero(np.asarray(occupancy) > 0)
    xy = np.asarray(origin, dtype=np.float64).reshape(2) + (np.column_stack([cols, rows]) + 0.5) * resolution
    z = ground_height(ground, xy) if ground is not None and len(xy) else np.zeros(len(xy))
    return np.column_stack([xy, z + lift]).astype(np.float32)


def ray_surface_point(origin: np.ndarray, direction: np.ndarray, ground: dict | None) -> np.ndarray | None:
    """(3,) point where a click's ray meets the ground: z = 0 without a ground field, else the field's surface
    (the 3D map's ground under the click, so a seed on a raised yard lands on the yard). None if it points up."""
    o, d = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
    if d[2] > -1e-9:
        return None
    height = 0.0
    for _ in range(GROUND_ITERATIONS if ground is not None else 1):
        t = (height - o[2]) / d[2]
        if t <= 0:
            return None
        point = o + t * d
        if ground is None:
            break
        height = float(ground_height(ground, point[:2])[0])
    return np.array([point[0], point[1], height])

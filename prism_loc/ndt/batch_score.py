"""The NDT score (Magnusson 2009 eqs. 6.9, 6.10) of one cloud at many poses at once: NDT-MCL's sensor model.

Saarinen et al. IROS 2013 weight each particle by the point-to-distribution score of the scan at its pose; for
P particles and M points that is P x M transformed points, each looked up in the voxel map and scored. Particles
are processed in blocks of about `chunk_pairs` (point, voxel) candidates so the temporaries stay a few MB
whatever P is; there is no Python loop over particles or points, only over the blocks.

`score_poses(map, points, poses)` equals `score.score(map, points, pose)` for each pose (to round-off).
With numba installed (optional, imported lazily), `backend="auto"` runs the fused kernel of `batch_numba`
instead; `backend="numpy"` is the reference it is tested against.
"""

from __future__ import annotations

import weakref

import numpy as np

from prism_loc.ndt.dense_index import DenseIndex
from prism_loc.ndt.euler import rotation_matrices
from prism_loc.ndt.score import DEFAULT_OUTLIER_RATIO, gauss_constants
from prism_loc.ndt.voxel_map import KEY_BITS, KEY_FIELD_OFFSET, MAX_INDEX, NEIGHBOUR_OFFSETS, NdtVoxelMap, key_deltas

BACKENDS = ("auto", "numpy", "numba")
DEFAULT_CHUNK_PAIRS = 1 << 15  # (point, voxel) candidates per block: temporaries of ~0.3 MB each stay in cache
_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # NdtVoxelMap -> its _build_table
_NO_DENSE = DenseIndex(np.zeros((1, 3), dtype=np.int64), KEY_FIELD_OFFSET)  # the kernel's arguments for "no grid"


def planar_poses(xy_yaw: np.ndarray, z_roll_pitch: np.ndarray = (0.0, 0.0, 0.0)) -> np.ndarray:
    """(P, 6) poses (x, y, z, roll, pitch, yaw) from planar particles (P, 3) x, y (m), yaw (rad) and z (m),
    roll, pitch (rad), either one (3,) for all particles or (P, 3) per particle."""
    xy_yaw = np.asarray(xy_yaw, dtype=float).reshape(-1, 3)
    zrp = np.broadcast_to(np.asarray(z_roll_pitch, dtype=float), xy_yaw.shape)
    return np.stack([xy_yaw[:, 0], xy_yaw[:, 1], zrp[:, 0], zrp[:, 1], zrp[:, 2], xy_yaw[:, 2]], axis=1)


def score_poses(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    poses: np.ndarray,
    outlier_ratio: float = DEFAULT_OUTLIER_RATIO,
    neighbours: int = 1,
    convention: str = "rpy",
    chunk_pairs: int = DEFAULT_CHUNK_PAIRS,
    backend: str = "auto",
) -> np.ndarray:
    """(P,) scores of (M, 3) sensor-frame points (m) at (P, 6) poses (x, y, z m; roll, pitch, yaw rad) or
    (P, 4, 4) sensor-to-map transforms. Eq. 6.10 per pose: the sum of -d1 exp(-d2 / 2 x'^T Sigma^-1 x').

    backend: "numpy" (the reference), "numba" (the fused kernel; an error without numba) or "auto" (numba when
    installed). chunk_pairs: (point, voxel) candidates per numpy block, bounding its temporaries.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)  # one numba layout, one compile
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 3 and poses.shape[1:] == (4, 4):
        rot, trans = poses[:, :3, :3], poses[:, :3, 3]
    elif poses.ndim == 2 and poses.shape[1] == 6:
        rot, trans = rotation_matrices(poses[:, 3:], convention), poses[:, :3]
    else:
        raise ValueError(f"poses must be (P, 6) or (P, 4, 4), got {poses.shape}")
    n_poses, n_points = len(rot), len(points)
    out = np.zeros(n_poses)
    if n_points == 0 or len(ndt_map) == 0:
        return out
    d1, d2 = gauss_constants(ndt_map.resolution, outlier_ratio)
    deltas = key_deltas(neighbours)
    if not (np.isfinite(points).all() and np.isfinite(rot).all() and np.isfinite(trans).all()):
        raise ValueError("points and poses must be finite")
    table = _map_table(ndt_map)
    kernel = _numba_kernel() if backend != "numpy" else None
    if kernel is None and backend == "numba":
        raise ValueError("backend 'numba' needs the numba package (pip install numba)")
    if kernel is not None:
        index, dense = ndt_map.hash_index, ndt_map.dense_index
        lo, hi = KEY_FIELD_OFFSET - MAX_INDEX - 2, KEY_FIELD_OFFSET + MAX_INDEX + 2
        grid = _NO_DENSE if dense is None else dense
        sums = kernel(points, np.ascontiguousarray(rot), np.ascontiguousarray(trans), ndt_map.resolution,
                      float(KEY_FIELD_OFFSET), d2, table, dense is not None, grid.cells, grid.origin,
                      np.asarray(grid.shape, dtype=np.int64), grid.low, grid.high,
                      grid.deltas(NEIGHBOUR_OFFSETS[neighbours]), float(lo), float(hi), KEY_BITS, deltas,
                      index.table_keys, index.table_values, index.size_bits, index.max_probe)  # fmt: skip
        return -d1 * sums
    block = max(1, chunk_pairs // (n_points * len(deltas)))
    for start in range(0, n_poses, block):
        stop = min(start + block, n_poses)
        out[start:stop] = _block_scores(ndt_map, points, rot[start:stop], trans[start:stop], deltas, table, d2)
    return -d1 * out


def score_planar(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    xy_yaw: np.ndarray,
    z_roll_pitch: np.ndarray = (0.0, 0.0, 0.0),
    outlier_ratio: float = DEFAULT_OUTLIER_RATIO,
    neighbours: int = 1,
    chunk_pairs: int = DEFAULT_CHUNK_PAIRS,
    backend: str = "auto",
) -> np.ndarray:
    """(P,) scores at planar particles (P, 3) x, y, yaw with z, roll, pitch (3,) or (P, 3); ROS "rpy" angles,
    so yaw is the heading whatever the tilt."""
    poses = planar_poses(xy_yaw, z_roll_pitch)
    return score_poses(ndt_map, points, poses, outlier_ratio, neighbours, "rpy", chunk_pairs, backend)


def _numba_kernel():
    """batch_numba.lane_scores, or None when numba is not installed (imported on first use only)."""
    try:
        from prism_loc.ndt.batch_numba import lane_scores
    except ImportError:
        return None
    return lane_scores


def _map_table(ndt_map: NdtVoxelMap) -> np.ndarray:
    """The map's `_build_table`, built once per map (0.27 ms a call at 940 voxels, 2 % of an ndt3d update)."""
    table = _TABLES.get(ndt_map)
    if table is None:
        table = _TABLES[ndt_map] = _build_table(ndt_map)
    return table


def _build_table(ndt_map: NdtVoxelMap) -> np.ndarray:
    """(V + 1, 9) per voxel: mean in offset voxel units (mu / resolution + KEY_FIELD_OFFSET), then the upper
    triangle of resolution^2 Sigma^-1 with off-diagonals doubled, so q = x'^T Sigma^-1 x' in those units.
    Row V stands for "no voxel": a mean 10^7 voxels away and Sigma^-1 = I give exp(-d2 q / 2) = 0."""
    rows, cols = np.triu_indices(3)
    table = np.empty((len(ndt_map) + 1, 9))
    table[:-1, :3] = ndt_map.means / ndt_map.resolution + KEY_FIELD_OFFSET
    table[:-1, 3:] = ndt_map.inverse_covariances[:, rows, cols] * ndt_map.resolution**2
    table[:-1, [4, 5, 7]] *= 2.0  # xy, xz, yz appear twice in the quadratic form
    table[-1] = [-1e7, -1e7, -1e7, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    return table


def _block_scores(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    rot: np.ndarray,
    trans: np.ndarray,
    deltas: np.ndarray,
    table: np.ndarray,
    d2: float,
) -> np.ndarray:
    """(p,) sums of exp(-d2 / 2 q) over the (point, voxel) pairs of a block of p poses."""
    n_poses, n_points = len(rot), len(points)
    res = ndt_map.resolution
    # One GEMM transforms the points for every pose straight into offset voxel units, (M, p, 3):
    # u = (R p + t) / resolution + KEY_FIELD_OFFSET, whose integer part is the shifted voxel index.
    # (It equals voxel_keys' floor((R p + t) / resolution) except within ~1e-9 voxel of a voxel face.)
    stacked = np.swapaxes(rot, 1, 2).transpose(1, 0, 2).reshape(3, 3 * n_poses) / res
    units = (points @ stacked).reshape(n_points, n_poses, 3)
    units += trans / res + KEY_FIELD_OFFSET
    # clamp as voxel_keys does (points are finite here): +-1 neighbours stay inside the 21-bit fields
    idx = np.clip(units, KEY_FIELD_OFFSET - MAX_INDEX - 2, KEY_FIELD_OFFSET + MAX_INDEX + 2).astype(np.int64)
    keys = (idx[..., 0] << (2 * KEY_BITS)) | (idx[..., 1] << KEY_BITS) | idx[..., 2]
    if len(deltas) > 1:
        keys = keys[..., None] + deltas  # (M, p, K)
        units = units[:, :, None, :]
    rows = table[ndt_map.hash_index.lookup(keys)]
    dx, dy, dz = (units[..., i] - rows[..., i] for i in range(3))  # contiguous (M, p[, K]) each
    c = rows[..., 3:]
    q = dx * (c[..., 0] * dx + c[..., 1] * dy + c[..., 2] * dz) + dy * (c[..., 3] * dy + c[..., 4] * dz)
    q += c[..., 5] * dz * dz
    e = np.exp(-0.5 * d2 * q)
    return e.reshape(n_points, n_poses, -1).sum(axis=(0, 2))

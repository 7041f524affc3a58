"""The NDT voxel map: one normal distribution (mean, covariance) per occupied cubic voxel (Magnusson 2009 ch. 6).

A point p (m) falls into voxel floor(p / resolution); the three integer indices are packed into one int64 key
(21 bits each), and the voxels are kept sorted by key, so looking up any batch of points is one `np.searchsorted`
(beluga's sparse value grid, `beluga/sensor/data/sparse_value_grid.hpp`, as sorted arrays). A voxel keeps its
distribution only with at least `min_points` points (PCL's `min_points_per_voxel_`, 6), and its covariance is
regularised as Magnusson 2009 sec. 6.2 and PCL's VoxelGridCovariance do: eigenvalues smaller than `eigen_ratio`
times the largest are raised to it, so a planar patch gets a thin but invertible ellipsoid.

Lookup modes follow ndt_omp's neighbour searches: 1 = the containing voxel (DIRECT1), 7 = it and its 6 face
neighbours (DIRECT7). PCL's own NDT searches voxel centroids within one resolution by kd-tree instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from prism_loc.ndt.dense_index import DenseIndex
from prism_loc.ndt.voxel_hash import VoxelHash

KEY_BITS = 21  # bits per packed index
_OFFSET = 1 << (KEY_BITS - 1)  # index 0 maps to the middle of each field
# Map voxels have |index| <= MAX_INDEX; queries are clamped to |index| <= MAX_INDEX + 2, so a clamped query and
# its +-1 neighbours stay inside their 21-bit field (no carry into the next) and never meet a map voxel.
MAX_INDEX = _OFFSET - 4
_CLAMP = float(MAX_INDEX + 2)
KEY_FIELD_OFFSET = _OFFSET
NEIGHBOUR_OFFSETS = {
    1: np.zeros((1, 3), dtype=np.int64),
    # the containing voxel first, then -x, +x, -y, +y, -z, +z
    7: np.array([[0, 0, 0], [-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=np.int64),
}

ELLIPSOID_RADIUS = 20.0  # m; NDT voxels drawn around the estimate (ellipsoids_near)


def pack_indices(indices: np.ndarray) -> np.ndarray:
    """(...,) int64 keys of (..., 3) int64 voxel indices with |index| <= MAX_INDEX; key order is (ix, iy, iz)."""
    shifted = indices + _OFFSET
    return (shifted[..., 0] << (2 * KEY_BITS)) | (shifted[..., 1] << KEY_BITS) | shifted[..., 2]


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """(..., 3) int64 voxel indices of (...,) int64 keys; the inverse of `pack_indices`."""
    mask = (1 << KEY_BITS) - 1
    return np.stack([(keys >> (2 * KEY_BITS)) & mask, (keys >> KEY_BITS) & mask, keys & mask], axis=-1) - _OFFSET


def key_deltas(neighbours: int) -> np.ndarray:
    """(K,) int64 key differences of the lookup's neighbour offsets (packing is linear without carries)."""
    if neighbours not in NEIGHBOUR_OFFSETS:
        raise ValueError(f"neighbours must be 1 or 7, got {neighbours}")
    off = NEIGHBOUR_OFFSETS[neighbours]
    return (off[:, 0] << (2 * KEY_BITS)) + (off[:, 1] << KEY_BITS) + off[:, 2]


def voxel_keys(points: np.ndarray, resolution: float) -> np.ndarray:
    """Keys (...,) int64 of the voxels floor(p / resolution) containing (..., 3) points p (m).

    Points farther than MAX_INDEX voxels from the origin, or not finite, get keys that match no map voxel.
    """
    scaled = np.floor(np.asarray(points, dtype=np.float64) / resolution)
    # fmax / fmin send NaN to the clamp too (they return the non-NaN operand)
    np.fmax(scaled, -_CLAMP, out=scaled)
    np.fmin(scaled, _CLAMP, out=scaled)
    return pack_indices(scaled.astype(np.int64))


@dataclass(frozen=True, eq=False)
class NdtVoxelMap:
    """Per-voxel normal distributions, V voxels sorted by key. Lengths in m, covariances in m^2.

    keys (V,) int64 ascending; indices (V, 3) int64 voxel indices (voxel i spans indices[i] * resolution to
    (indices[i] + 1) * resolution); counts (V,) int64 points per voxel; means (V, 3); covariances (V, 3, 3),
    regularised; inverse_covariances (V, 3, 3); eigenvalues (V, 3) ascending, of the regularised covariance;
    eigenvectors (V, 3, 3), column k for eigenvalue k; raw_eigenvalues (V, 3) ascending, before regularisation.
    """

    resolution: float  # m, voxel edge
    min_points: int
    eigen_ratio: float
    keys: np.ndarray
    indices: np.ndarray
    counts: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    inverse_covariances: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    raw_eigenvalues: np.ndarray

    @classmethod
    def build(
        cls, points: np.ndarray, resolution: float, min_points: int = 6, eigen_ratio: float = 0.01
    ) -> NdtVoxelMap:
        """The voxel map of (N, 3) points (m) at `resolution` (m, voxel edge).

        min_points: fewest points a voxel needs to keep its distribution (>= 3 for a full-rank 3D covariance;
        PCL's default 6). eigen_ratio: the smallest allowed eigenvalue as a fraction of the voxel's largest
        (Magnusson 2009 sec. 6.2; PCL's `min_covar_eigvalue_mult_` 0.01). Voxels whose points all coincide
        (largest eigenvalue below (1e-6 resolution)^2) have no shape to model and are dropped, as PCL drops
        voxels whose covariance it cannot invert.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {points.shape}")
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {resolution}")
        if min_points < 2:
            raise ValueError(f"min_points must be >= 2 (a covariance needs n - 1 > 0), got {min_points}")
        if not 0.0 < eigen_ratio <= 1.0:
            raise ValueError(f"eigen_ratio must be in (0, 1], got {eigen_ratio}")
        if not np.isfinite(points).all():
            raise ValueError("points must be finite (drop NaN points first)")
        if np.abs(np.floor(points / resolution)).max(initial=0.0) > MAX_INDEX:
            raise ValueError(f"points beyond {MAX_INDEX} voxels from the origin at resolution {resolution} m")

        keys = voxel_keys(points, resolution)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
        counts = np.diff(np.r_[starts, len(sorted_keys)])
        # only the points of voxels with enough of them take part in the statistics
        voxel_of_point = np.repeat(counts >= min_points, counts)
        order, sorted_keys = order[voxel_of_point], sorted_keys[voxel_of_point]
        counts = counts[counts >= min_points]
        if len(counts) == 0:
            return cls._empty(resolution, min_points, eigen_ratio)
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        uniq = sorted_keys[starts]

        # two passes (mean, then centred products) so map coordinates far from the origin lose no precision
        pts = points[order]
        means = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
        centred = pts - np.repeat(means, counts, axis=0)
        rows, cols = np.triu_indices(3)
        products = centred[:, rows] * centred[:, cols]
        upper = np.add.reduceat(products, starts, axis=0)
        cov = np.empty((len(counts), 3, 3))
        cov[:, rows, cols] = upper
        cov[:, cols, rows] = upper
        cov /= (counts - 1)[:, None, None]  # unbiased, as PCL (and Magnusson eq. 6.2's 1 / (m - 1))

        raw_eig, vecs = np.linalg.eigh(cov)
        raw_eig = np.maximum(raw_eig, 0.0)  # round-off can make a flat voxel's smallest eigenvalue -1e-18
        largest = raw_eig[:, 2]
        shaped = largest > (1e-6 * resolution) ** 2
        raw_eig, vecs, largest = raw_eig[shaped], vecs[shaped], largest[shaped]
        # Magnusson 2009 sec. 6.2: lambda_k < eigen_ratio * lambda_3 -> lambda_k = eigen_ratio * lambda_3
        eig = np.maximum(raw_eig, eigen_ratio * largest[:, None])
        vt = np.swapaxes(vecs, 1, 2)
        cov_reg = (vecs * eig[:, None, :]) @ vt
        icov = (vecs / eig[:, None, :]) @ vt
        uniq = uniq[shaped]
        # the exact inverse of a symmetric matrix is symmetric; remove the round-off asymmetry
        icov = 0.5 * (icov + np.swapaxes(icov, 1, 2))
        cov_reg = 0.5 * (cov_reg + np.swapaxes(cov_reg, 1, 2))
        return cls(
            resolution=float(resolution),
            min_points=int(min_points),
            eigen_ratio=float(eigen_ratio),
            keys=uniq,
            indices=unpack_keys(uniq),
            counts=counts[shaped],
            means=means[shaped],
            covariances=cov_reg,
            inverse_covariances=icov,
            eigenvalues=eig,
            eigenvectors=vecs,
            raw_eigenvalues=raw_eig,
        )

    @classmethod
    def _empty(cls, resolution: float, min_points: int, eigen_ratio: float) -> NdtVoxelMap:
        z3 = np.zeros((0, 3))
        z33 = np.zeros((0, 3, 3))
        i0 = np.zeros(0, np.int64)
        return cls(
            float(resolution),
            int(min_points),
            float(eigen_ratio),
            i0,
            np.zeros((0, 3), np.int64),
            i0,
            z3,
            z33,
            z33,
            z3,
            z33,
            z3,
        )

    def __len__(self) -> int:
        return int(self.keys.shape[0])

    def lookup(self, points: np.ndarray, neighbours: int = 1) -> np.ndarray:
        """(..., K) int64 voxel numbers (rows of means etc.) for (..., 3) query points (m); -1 where none.

        neighbours = 1: the voxel containing the point (K = 1). neighbours = 7: that voxel, then its face
        neighbours -x, +x, -y, +y, -z, +z (K = 7). Points outside every voxel, or not finite, get -1.
        """
        keys = voxel_keys(points, self.resolution)
        return self.lookup_keys(keys[..., None] + key_deltas(neighbours))

    def lookup_keys(self, keys: np.ndarray) -> np.ndarray:
        """Voxel numbers (same shape as keys) of int64 voxel keys, -1 for keys not in the map (searchsorted)."""
        if len(self) == 0:
            return np.full(np.shape(keys), -1, dtype=np.int64)
        slot = np.searchsorted(self.keys, keys)
        np.minimum(slot, len(self) - 1, out=slot)
        return np.where(self.keys[slot] == keys, slot, -1)

    @cached_property
    def hash_index(self) -> VoxelHash:
        """O(1) key lookups for the batched score (`VoxelHash`; missing keys map to len(self)); built on first use."""
        return VoxelHash(self.keys)

    @cached_property
    def dense_index(self) -> DenseIndex | None:
        """The voxel numbers on a dense grid of the map's box for the batched score's kernel (`DenseIndex`), or None
        when the box exceeds dense_index.MAX_CELLS (the kernel then hashes); built on first use."""
        return DenseIndex.build(self.indices, KEY_FIELD_OFFSET)

    @property
    def centres(self) -> np.ndarray:
        """(V, 3) voxel centres, m."""
        return (self.indices + 0.5) * self.resolution

    @property
    def planarity(self) -> np.ndarray:
        """(V,) (lambda_2 - lambda_1) / lambda_3 of the raw eigenvalues (ascending lambda_1..3), in [0, 1].

        Weinmann et al. 2015's dimensionality feature: 1 for points on a plane, 0 for a line or an isotropic blob.
        """
        lam = self.raw_eigenvalues
        return (lam[:, 1] - lam[:, 0]) / lam[:, 2]

    @property
    def normals(self) -> np.ndarray:
        """(V, 3) unit eigenvector of the smallest eigenvalue: a planar voxel's surface normal (sign arbitrary)."""
        return self.eigenvectors[:, :, 0]


def ellipsoids_near(ndt_map: NdtVoxelMap, centre: np.ndarray, radius: float = ELLIPSOID_RADIUS) -> dict:
    """The `drawables["ellipsoids"]` of a 3D backend (prism_loc.backend): {"means" (V, 3), "covariances" (V, 3, 3),
    "values" (V,) planarity in [0, 1]} of the voxels whose mean lies within `radius` m (horizontally) of `centre`
    (3,), the NDT voxels around the robot that ndt3d scores and fusion3d registers against."""
    near = np.hypot(ndt_map.means[:, 0] - centre[0], ndt_map.means[:, 1] - centre[1]) <= radius
    return {
        "means": ndt_map.means[near].copy(),
        "covariances": ndt_map.covariances[near].copy(),
        "values": np.clip(ndt_map.planarity[near], 0.0, 1.0),
    }

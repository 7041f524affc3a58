"""The NDT score with PCL's neighbourhood: every voxel whose mean lies within a radius of the point (numpy).

PCL's NormalDistributionsTransform scores each transformed point against all voxels whose centroid lies within
`resolution_` of it (`target_cells_.radiusSearch(x_trans_pt, resolution_, ...)`, a kd-tree over the centroids).
A mean lies inside its voxel, so for a radius <= resolution only the 27 voxels around the point's own can hold
such a mean: the same set is found by 27 hash lookups and a distance test, no kd-tree. On the ndt_omp pair this
neighbourhood puts the optimum 4.8 mm / 0.085 deg from small_gicp's, against 7.5 mm / 0.099 deg for the 7 face
neighbours (ndt_omp's DIRECT7) and 10.4 mm / 0.138 deg for the own voxel alone (resolution 2 m).

`radius_score_derivatives` is the numpy reference of this mode (the numba kernel of `score_numba` is tested
against it); its arithmetic is `score.score_derivatives`'s (Magnusson 2009 eqs. 6.9-6.13) over other pairs.
"""

from __future__ import annotations

import numpy as np

from prism_loc.ndt.euler import as_pose_vector, rotation_derivatives
from prism_loc.ndt.score import DEFAULT_OUTLIER_RATIO, NdtScore, gauss_constants
from prism_loc.ndt.voxel_map import KEY_BITS, NdtVoxelMap, voxel_keys

RADIUS_NEIGHBOURS = 27  # the `neighbours` value that selects this mode
# the 3 x 3 x 3 block of voxel offsets, the point's own voxel first
OFFSETS_27 = np.array(sorted(np.ndindex(3, 3, 3), key=lambda o: o != (1, 1, 1)), dtype=np.int64) - 1
DELTAS_27 = (OFFSETS_27[:, 0] << (2 * KEY_BITS)) + (OFFSETS_27[:, 1] << KEY_BITS) + OFFSETS_27[:, 2]


def radius_pairs(ndt_map: NdtVoxelMap, transformed: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(point index (L,), voxel number (L,)) of every voxel whose mean is within `radius` m (<= resolution) of
    each (M, 3) map-frame point."""
    if not 0 < radius <= ndt_map.resolution:
        raise ValueError(f"radius must be in (0, resolution = {ndt_map.resolution}] m, got {radius}")
    voxels = ndt_map.lookup_keys(voxel_keys(transformed, ndt_map.resolution)[:, None] + DELTAS_27)
    point, slot = np.nonzero(voxels >= 0)
    voxel = voxels[point, slot]
    near = np.einsum("li,li->l", d := transformed[point] - ndt_map.means[voxel], d) <= radius * radius
    return point[near], voxel[near]


def radius_score_derivatives(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    pose: np.ndarray,
    radius: float | None = None,
    outlier_ratio: float = DEFAULT_OUTLIER_RATIO,
    convention: str = "rpy",
    order: int = 2,
) -> NdtScore:
    """As `score.score_derivatives`, over the pairs of `radius_pairs` (radius: the map's resolution if None)."""
    points = np.asarray(points, dtype=np.float64)
    p = as_pose_vector(pose, convention)
    d1, d2 = gauss_constants(ndt_map.resolution, outlier_ratio)
    rot, d_rot, d2_rot = rotation_derivatives(p[3:], convention)
    transformed = points @ rot.T + p[:3]
    pi, vi = radius_pairs(ndt_map, transformed, ndt_map.resolution if radius is None else radius)
    icov = ndt_map.inverse_covariances[vi]
    diff = transformed[pi] - ndt_map.means[vi]
    b = np.einsum("lij,lj->li", icov, diff)
    e = np.exp(-0.5 * d2 * np.einsum("li,li->l", diff, b))
    value = float(-d1 * e.sum())  # eqs. 6.9, 6.10
    if order < 1 or len(pi) == 0:
        return NdtScore(value, np.zeros(6), np.zeros((6, 6)) if order >= 2 else None, len(pi))
    jac_angles = np.einsum("kab,mb->mak", d_rot, points)  # eq. 6.19
    ja = jac_angles[pi]
    a = np.concatenate([b, np.einsum("la,lak->lk", b, ja)], axis=1)
    w = d1 * d2 * e
    gradient = w @ a  # eq. 6.12
    if order < 2:
        return NdtScore(value, gradient, None, len(pi))
    hessian = -d2 * (a * w[:, None]).T @ a  # eq. 6.13
    wb = np.zeros((len(points), 3))
    np.add.at(wb, pi, b * w[:, None])
    hessian[3:, 3:] += np.einsum("ijab,mb,ma->ij", d2_rot, points, wb)  # eqs. 6.20, 6.21
    wc = icov * w[:, None, None]
    cross = np.einsum("lab,lbk->ak", wc, ja)
    hessian[:3, :3] += wc.sum(axis=0)
    hessian[:3, 3:] += cross
    hessian[3:, :3] += cross.T
    hessian[3:, 3:] += np.einsum("lak,lab,lbj->kj", ja, wc, ja)
    return NdtScore(value, gradient, hessian, len(pi))

"""The point-to-distribution NDT score of a cloud against an `NdtVoxelMap`, with its 6-DoF gradient and Hessian.

Magnusson 2009 ch. 6 (PCL's NormalDistributionsTransform computes the same): a point x transformed by the pose
p = (x, y, z, roll, pitch, yaw) into the map, x' = T(p, x) - mu for each voxel it is matched with, scores

    s = sum over pairs of -d1 exp(-d2 / 2 x'^T Sigma^-1 x')                       (eqs. 6.9, 6.10)

with d1 < 0, d2 > 0 from the outlier ratio and the voxel size (eq. 6.8, `gauss_constants`); s is positive and
larger is better, as PCL's `score`. Its gradient (eq. 6.12) and Hessian (eq. 6.13) use the point's Jacobian and
second derivatives w.r.t. the pose (eqs. 6.17-6.21), built in `euler.py` for either Euler convention. Everything
is vectorised over the (point, voxel) pairs of the 1- or 7-voxel lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.ndt.euler import as_pose_vector, rotation_derivatives
from prism_loc.ndt.voxel_map import NdtVoxelMap

DEFAULT_OUTLIER_RATIO = 0.55  # PCL's NormalDistributionsTransform::outlier_ratio_


def gauss_constants(resolution: float, outlier_ratio: float = DEFAULT_OUTLIER_RATIO) -> tuple[float, float]:
    """(d1, d2) of Magnusson 2009 eq. 6.8 for voxels of `resolution` m and the outlier ratio in [0, 1).

    The score of one point is the log of a normal plus a uniform outlier density, p = c1 exp(-q / 2) + c2,
    approximated by a Gaussian d1 exp(-d2 q / 2) + d3 that agrees at q = 0 and q = 1 (eq. 6.8); the constants
    are computed exactly as PCL's `gauss_d1_`, `gauss_d2_`: c1 = 10 (1 - outlier_ratio),
    c2 = outlier_ratio / resolution^3, d3 = -log(c2), d1 = -log(c1 + c2) - d3,
    d2 = -2 log((-log(c1 exp(-1/2) + c2) - d3) / d1).
    """
    if not 0.0 <= outlier_ratio < 1.0:
        raise ValueError(f"outlier_ratio must be in [0, 1), got {outlier_ratio}")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0 m, got {resolution}")
    c1 = 10.0 * (1.0 - outlier_ratio)
    c2 = outlier_ratio / resolution**3
    d3 = -np.log(c2)
    d1 = -np.log(c1 + c2) - d3
    d2 = -2.0 * np.log((-np.log(c1 * np.exp(-0.5) + c2) - d3) / d1)
    return float(d1), float(d2)


@dataclass(frozen=True)
class NdtScore:
    """The score at one pose and its derivatives w.r.t. (x, y, z, roll, pitch, yaw) (m, rad)."""

    value: float  # eq. 6.10, >= 0, larger is better
    gradient: np.ndarray  # (6,), eq. 6.12
    hessian: np.ndarray  # (6, 6), eq. 6.13; None when not asked for
    pairs: int  # (point, voxel) pairs that contributed


def match_pairs(ndt_map: NdtVoxelMap, transformed: np.ndarray, neighbours: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(point index (L,), voxel number (L,)) of every (point, voxel) pair of (M, 3) map-frame points."""
    voxels = ndt_map.lookup(transformed, neighbours)
    point, slot = np.nonzero(voxels >= 0)
    return point, voxels[point, slot]


def point_values(ndt_map: NdtVoxelMap, world: np.ndarray, d2: float) -> np.ndarray:
    """(M,) in [0, 1]: each map-frame point's term of the score (eq. 6.9) in its own voxel over the best (-d1), so 1
    at a voxel's mean and 0 outside every voxel; what the 3D backends colour their scans by."""
    voxel = ndt_map.lookup(world)[:, 0]
    out = np.zeros(len(world))
    hit = voxel >= 0
    d = world[hit] - ndt_map.means[voxel[hit]]
    q = np.einsum("mi,mij,mj->m", d, ndt_map.inverse_covariances[voxel[hit]], d)
    out[hit] = np.exp(-0.5 * d2 * q)
    return out


def _quadratic(icov: np.ndarray, diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sigma^-1 x' (L, 3) and x'^T Sigma^-1 x' (L,)."""
    b = np.einsum("lij,lj->li", icov, diff)
    return b, np.einsum("li,li->l", diff, b)


def score(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    pose: np.ndarray,
    outlier_ratio: float = DEFAULT_OUTLIER_RATIO,
    neighbours: int = 1,
    convention: str = "rpy",
) -> float:
    """Eq. 6.10 for (M, 3) sensor-frame points (m) at a (6,) pose or (4, 4) transform (sensor to map)."""
    return score_derivatives(ndt_map, points, pose, outlier_ratio, neighbours, convention, order=0).value


def score_derivatives(
    ndt_map: NdtVoxelMap,
    points: np.ndarray,
    pose: np.ndarray,
    outlier_ratio: float = DEFAULT_OUTLIER_RATIO,
    neighbours: int = 1,
    convention: str = "rpy",
    order: int = 2,
) -> NdtScore:
    """Score (order >= 0), gradient (order >= 1) and Hessian (order 2) of (M, 3) points at a pose.

    pose: (6,) x, y, z (m), roll, pitch, yaw (rad) in `convention` ("rpy": R = Rz Ry Rx, ROS; "xyz":
    R = Rx Ry Rz, Magnusson / PCL), or a (4, 4) sensor-to-map transform whose angles are taken in it. The
    derivatives are w.r.t. that 6-vector. Unfilled orders are zeros (gradient) or None (Hessian).
    """
    points = np.asarray(points, dtype=np.float64)
    p = as_pose_vector(pose, convention)
    d1, d2 = gauss_constants(ndt_map.resolution, outlier_ratio)
    rot, d_rot, d2_rot = rotation_derivatives(p[3:], convention)
    transformed = points @ rot.T + p[:3]
    pi, vi = match_pairs(ndt_map, transformed, neighbours)
    icov = ndt_map.inverse_covariances[vi]
    diff = transformed[pi] - ndt_map.means[vi]  # x'_k of eq. 6.9
    b, q = _quadratic(icov, diff)
    e = np.exp(-0.5 * d2 * q)
    value = float(-d1 * e.sum())  # eqs. 6.9, 6.10
    gradient = np.zeros(6)
    if order < 1 or len(pi) == 0:
        return NdtScore(value, gradient, np.zeros((6, 6)) if order >= 2 else None, len(pi))

    # eq. 6.18: dx'/dp = [I_3 | dR/droll x, dR/dpitch x, dR/dyaw x]; jac_angles[m, row, k] (eq. 6.19)
    jac_angles = np.einsum("kab,mb->mak", d_rot, points)
    a_ang = np.einsum("la,lak->lk", b, jac_angles[pi])
    a = np.concatenate([b, a_ang], axis=1)  # x'^T Sigma^-1 dx'/dp_i, (L, 6)
    w = d1 * d2 * e
    gradient = w @ a  # eq. 6.12
    if order < 2:
        return NdtScore(value, gradient, None, len(pi))

    # eq. 6.13, term by term: -d2 (x' S dx'/dp_i)(x' S dx'/dp_j) + x' S d2x'/dp_i dp_j + dx'/dp_j^T S dx'/dp_i
    hessian = -d2 * (a * w[:, None]).T @ a
    # second derivatives are non-zero only between angles (eqs. 6.20, 6.21): d2R/dtheta_i dtheta_j x
    wb = np.zeros((len(points), 3))
    np.add.at(wb, pi, b * w[:, None])  # sum over each point's voxels before the per-point second derivative
    hessian[3:, 3:] += np.einsum("ijab,mb,ma->ij", d2_rot, points, wb)
    wc = icov * w[:, None, None]
    ja = jac_angles[pi]
    cross = np.einsum("lab,lbk->ak", wc, ja)  # sum w Sigma^-1 (dx'/dangle): the translation-angle block
    hessian[:3, :3] += wc.sum(axis=0)
    hessian[:3, 3:] += cross
    hessian[3:, :3] += cross.T
    hessian[3:, 3:] += np.einsum("lak,lab,lbj->kj", ja, wc, ja)
    return NdtScore(value, gradient, hessian, len(pi))

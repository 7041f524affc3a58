"""Euler-angle rotations of a 6-DoF pose (x, y, z, roll, pitch, yaw) and their first and second derivatives.

Two conventions, both with angles in rad:
- "rpy" (default): R = Rz(yaw) Ry(pitch) Rx(roll), ROS's fixed-axis roll-pitch-yaw (tf2 `setRPY`, URDF `rpy`),
  the order of the project's pose covariances. Yaw is the heading whatever roll and pitch are, which is what a
  planar particle filter (x, y, yaw with z, roll, pitch given) needs.
- "xyz": R = Rx(roll) Ry(pitch) Rz(yaw), Magnusson 2009 eq. 6.17 and PCL's NormalDistributionsTransform
  (`AngleAxis(roll, X) * AngleAxis(pitch, Y) * AngleAxis(yaw, Z)`), for parity with PCL.

The NDT Jacobian and Hessian of a transformed point (Magnusson 2009 eqs. 6.18-6.21) are, column by column,
(dR / d theta_i) p and (d2R / d theta_i d theta_j) p; here those matrices come from the product of the three
elemental rotations with one or two factors differentiated, so both conventions share one derivation.
Gimbal lock (pitch = +-pi/2) makes the angles of a matrix ambiguous; `pose_vector` then picks one solution.
"""

from __future__ import annotations

import numpy as np

CONVENTIONS = ("rpy", "xyz")
# factor order of the matrix product, as indices into (roll, pitch, yaw) = axes (x, y, z)
_FACTORS = {"rpy": (2, 1, 0), "xyz": (0, 1, 2)}


def _check(convention: str) -> tuple[int, int, int]:
    if convention not in _FACTORS:
        raise ValueError(f"Euler convention {convention!r} is not one of {CONVENTIONS}")
    return _FACTORS[convention]


def factor_axes(convention: str) -> tuple[int, int, int]:
    """The axes (0 x, 1 y, 2 z) of the elemental rotations in R's product, left to right."""
    return _check(convention)


def _elemental(axis: int, angle: np.ndarray, order: int = 0) -> np.ndarray:
    """(..., 3, 3) rotation about `axis` by `angle`, or its `order`-th derivative (0, 1 or 2) w.r.t. the angle."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    # d/da (c, s) = (-s, c); d2/da2 (c, s) = (-c, -s); the constant 1 on the axis differentiates to 0
    c, s, one = {0: (c, s, 1.0), 1: (-s, c, 0.0), 2: (-c, -s, 0.0)}[order]
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the rotation turns
    out[..., axis, axis] = one
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def _elemental_derivatives(axis: int, angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_elemental` of one angle for orders 0, 1, 2: the same entries (one cos and one sin, negated), built at once."""
    c, s = np.cos(np.asarray(angle, dtype=float)), np.sin(np.asarray(angle, dtype=float))
    out = []
    for cc, ss, one in ((c, s, 1.0), (-s, c, 0.0), (-c, -s, 0.0)):
        m = np.zeros((3, 3))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        m[axis, axis], m[i, i], m[j, j], m[i, j], m[j, i] = one, cc, cc, -ss, ss
        out.append(m)
    return out[0], out[1], out[2]


def rotation_matrices(angles: np.ndarray, convention: str = "rpy") -> np.ndarray:
    """(..., 3, 3) rotation matrices of (..., 3) angles (roll, pitch, yaw), rad."""
    angles = np.asarray(angles, dtype=float)
    a, b, c = _check(convention)
    return _elemental(a, angles[..., a]) @ _elemental(b, angles[..., b]) @ _elemental(c, angles[..., c])


def rotation_derivatives(angles: np.ndarray, convention: str = "rpy") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R (3, 3), dR (3, 3, 3) with dR[i] = dR / d theta_i, d2R (3, 3, 3, 3) with d2R[i, j] = d2R / d theta_i d theta_j.

    theta = (roll, pitch, yaw). Magnusson 2009 eq. 6.19 lists the entries of dR p and eq. 6.21 those of d2R p for
    the "xyz" convention; PCL's computeAngleDerivatives precomputes the same products (j_ang, h_ang).
    """
    angles = np.asarray(angles, dtype=float).reshape(3)
    factors = _check(convention)
    mats = [_elemental_derivatives(ax, angles[ax]) for ax in range(3)]
    # Each product is eye @ F0 @ F1 @ F2 left to right with the factors' derivative orders; the partial products
    # are shared between the 10 distinct ones (16 + 3 matrix products instead of 39: the same operands in the same
    # order, the same bits), which registration asks for at every evaluation.
    partial: dict[tuple[int, ...], np.ndarray] = {(): np.eye(3)}

    def product(orders: dict[int, int]) -> np.ndarray:
        key: tuple[int, ...] = ()
        for ax in factors:
            prefix, key = key, (*key, orders.get(ax, 0))
            if key not in partial:
                partial[key] = partial[prefix] @ mats[ax][key[-1]]
        return partial[key]

    d_r = np.empty((3, 3, 3))
    d2_r = np.empty((3, 3, 3, 3))
    for i in range(3):
        d_r[i] = product({i: 1})
        d2_r[i, i] = product({i: 2})
        for j in range(i):
            d2_r[i, j] = d2_r[j, i] = product({i: 1, j: 1})
    return product({}), d_r, d2_r


def pose_matrix(pose: np.ndarray, convention: str = "rpy") -> np.ndarray:
    """(..., 4, 4) homogeneous transforms of (..., 6) poses (x, y, z in m, roll, pitch, yaw in rad)."""
    pose = np.asarray(pose, dtype=float)
    out = np.zeros(pose.shape[:-1] + (4, 4))
    out[..., :3, :3] = rotation_matrices(pose[..., 3:6], convention)
    out[..., :3, 3] = pose[..., :3]
    out[..., 3, 3] = 1.0
    return out


def pose_vector(matrix: np.ndarray, convention: str = "rpy") -> np.ndarray:
    """(6,) pose (x, y, z, roll, pitch, yaw) of a (4, 4) rigid transform; the inverse of `pose_matrix`."""
    m = np.asarray(matrix, dtype=float)
    if m.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got shape {m.shape}")
    r = m[:3, :3]
    if _check(convention) == _FACTORS["rpy"]:
        # R = Rz Ry Rx: R[2, 0] = -sin(pitch), R[2, 1] / R[2, 2] = tan(roll), R[1, 0] / R[0, 0] = tan(yaw)
        pitch = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
        roll = np.arctan2(r[2, 1], r[2, 2])
        yaw = np.arctan2(r[1, 0], r[0, 0])
    else:
        # R = Rx Ry Rz: R[0, 2] = sin(pitch), -R[1, 2] / R[2, 2] = tan(roll), -R[0, 1] / R[0, 0] = tan(yaw)
        pitch = np.arcsin(np.clip(r[0, 2], -1.0, 1.0))
        roll = np.arctan2(-r[1, 2], r[2, 2])
        yaw = np.arctan2(-r[0, 1], r[0, 0])
    return np.array([m[0, 3], m[1, 3], m[2, 3], roll, pitch, yaw])


def as_pose_vector(pose: np.ndarray, convention: str = "rpy") -> np.ndarray:
    """A (6,) pose vector from a (6,) vector (returned as float) or a (4, 4) transform."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape == (6,):
        return pose
    if pose.shape == (4, 4):
        return pose_vector(pose, convention)
    raise ValueError(f"a pose is a (6,) vector (x, y, z, roll, pitch, yaw) or a (4, 4) transform, got {pose.shape}")

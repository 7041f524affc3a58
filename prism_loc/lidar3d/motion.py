"""The constant-velocity motion between scans, on SE(3): a twist from two registered poses, a pose predicted by it.

Between the poses T_a (at t_a) and T_b (at t_b) of base_link in the map, the body moved by D = T_a^-1 T_b; with
xi = Log(D) (the twist, translation rho and rotation vector phi) the motion at constant body velocity is
T(t) = T_a Exp(xi (t - t_a) / (t_b - t_a)) (Sola, Deray and Atchuthan 2018, "A micro Lie theory", eqs. 173-174 and
app. D), and xi / (t_b - t_a) = (v, w) is the `prism_loc.cloud.ConstantTwist` that deskews a sweep with the same
motion. What hdl_localization's UKF without an IMU (`use_imu: false`) and Autoware's ndt_scan_matcher without a twist
source predict from, in a closed form.
"""

from __future__ import annotations

import numpy as np

from prism_loc.cloud.deskew import se3_exp

SMALL_ANGLE = 1e-9  # rad; below it the rotation vector is read off the skew part of R (sin(theta) ~ theta)


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """(3,) rotation vector phi of a rotation matrix (3, 3): R = Exp(phi), |phi| in [0, pi]."""
    r = np.asarray(rotation, dtype=float)
    cos = np.clip(0.5 * (np.trace(r) - 1.0), -1.0, 1.0)
    theta = float(np.arccos(cos))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])  # 2 sin(theta) u
    if theta < SMALL_ANGLE:
        return 0.5 * axis
    if np.pi - theta > 1e-6:
        return theta / (2.0 * np.sin(theta)) * axis
    # near pi the skew part vanishes: the axis from R + I = 2 u u^T (its largest column)
    sym = r + np.eye(3)
    u = sym[:, int(np.argmax(np.diag(sym)))]
    u = u / np.linalg.norm(u)
    return theta * (u if u @ axis >= 0.0 else -u)


def se3_log(transform: np.ndarray) -> np.ndarray:
    """(6,) twist (rho, phi) with Exp(rho, phi) = transform (4, 4): phi from R, rho = V(phi)^-1 t."""
    phi = rotation_vector(transform[:3, :3])
    # V(phi) column by column: se3_exp's translation is V rho, linear in rho
    v = se3_exp(np.eye(3), np.tile(phi, (3, 1)))[1].T
    rho = np.linalg.solve(v, np.asarray(transform[:3, 3], dtype=float))
    return np.concatenate([rho, phi])


def se3_matrix(twist: np.ndarray) -> np.ndarray:
    """(4, 4) Exp of a (6,) twist (rho, phi)."""
    twist = np.asarray(twist, dtype=float)
    rotation, translation = se3_exp(twist[None, :3], twist[None, 3:])
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation[0], translation[0]
    return out


def body_twist(previous: np.ndarray, current: np.ndarray, dt: float) -> np.ndarray:
    """(6,) v (m/s), w (rad/s) in the body frame of the constant velocity that moves `previous` (4, 4) to `current`
    (4, 4) in dt s (> 0)."""
    return se3_log(np.linalg.inv(previous) @ current) / dt


def predict(pose: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """(4, 4) pose after dt s at the constant body twist (6,) from `pose` (4, 4)."""
    return pose @ se3_matrix(np.asarray(twist, dtype=float) * dt)

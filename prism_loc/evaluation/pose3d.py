"""Full poses as arrays for histories and metrics: position (..., 3) m plus unit quaternion (..., 4) x y z w.

A planar pose (x, y, yaw) lifts to z = 0 and a rotation about z by yaw, exactly as TUM files have always held
laser2d's poses (`quaternion_from_yaw`, w >= 0 for yaw in [-pi, pi)), so lifted rows print the same bytes.
"""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import (
    quaternion_conjugate,
    quaternion_from_yaw,
    quaternion_multiply,
    quaternion_rotate,
    quaternion_slerp,
    yaw_from_quaternion,
)


def lift_planar(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) x y yaw -> position (..., 3) with z = 0 and orientation (..., 4), a yaw-only quaternion."""
    poses = np.asarray(poses, dtype=float)
    position = np.concatenate([poses[..., :2], np.zeros_like(poses[..., :1])], axis=-1)
    return position, quaternion_from_yaw(poses[..., 2])


def planar_of(position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """(..., 3) x, y, yaw of full poses: the yaw of the ZYX Euler angles (REP-103), as `planar_pose_of`."""
    position = np.asarray(position, dtype=float)
    return np.concatenate([position[..., :2], yaw_from_quaternion(orientation)[..., None]], axis=-1)


def canonical(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with w >= 0 (q and -q are one rotation; one sign makes files reproducible)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def compose3d(
    a_position: np.ndarray, a_orientation: np.ndarray, b_position: np.ndarray, b_orientation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """a * b: the pose b given in frame a, expressed in a's parent (t = t_a + R_a t_b, q = q_a q_b)."""
    position = np.asarray(a_position, dtype=float) + quaternion_rotate(a_orientation, b_position)
    return position, canonical(quaternion_multiply(a_orientation, b_orientation))


def inverse3d(position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose b with a * b = identity: q^-1 = q*, t = -(R^T t_a)."""
    conjugate = quaternion_conjugate(orientation)
    return -quaternion_rotate(conjugate, position), canonical(conjugate)


def rotation_angle(q_reference: np.ndarray, q_estimate: np.ndarray) -> np.ndarray:
    """(...,) rad in [0, pi]: the angle of R_ref^T R_est (evo's APE "rotation angle", Grupp 2017).

    From the quaternion q_ref* q_est = (v, w): angle = 2 atan2(|v|, |w|), which keeps its precision near 0
    where arccos((trace - 1) / 2) loses half the digits.
    """
    relative = quaternion_multiply(quaternion_conjugate(q_reference), q_estimate)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., :3], axis=-1), np.abs(relative[..., 3]))


def interpolate_full(
    p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray, frac: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Position lerp and orientation slerp (Shoemake 1985) between rows, at fractions (M,) (outside [0, 1]:
    extended along the same segment)."""
    frac = np.asarray(frac, dtype=float)
    position = p0 + frac[:, None] * (p1 - p0)
    return position, canonical(quaternion_slerp(q0, q1, frac))

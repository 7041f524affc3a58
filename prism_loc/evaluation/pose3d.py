"""Full poses as arrays for histories and metrics: position (..., 3) m plus unit quaternion (..., 4) x y z w.

A planar pose (x, y, yaw) lifts to z = 0 and a rotation about z by yaw, exactly as TUM files have always held
laser2d's poses (`quaternion_from_yaw`, w >= 0 for yaw in [-pi, pi)), so lifted rows print the same bytes.
"""

from __future__ import annotations

import math
from typing import Any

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
    one = one_float_pose(a_position, a_orientation) and one_float_pose(b_position, b_orientation)
    if one:  # the replay's record, at every update of a 3D backend: Python floats, the same bits (issue 22)
        (ax, ay, az), a_q = np.asarray(a_position).tolist(), np.asarray(a_orientation).tolist()
        rx, ry, rz = _rotate(a_q, np.asarray(b_position).tolist())
        return np.array([ax + rx, ay + ry, az + rz]), _canonical(_multiply(a_q, np.asarray(b_orientation).tolist()))
    position = np.asarray(a_position, dtype=float) + quaternion_rotate(a_orientation, b_position)
    return position, canonical(quaternion_multiply(a_orientation, b_orientation))


def inverse3d(position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose b with a * b = identity: q^-1 = q*, t = -(R^T t_a)."""
    if one_float_pose(position, orientation):  # as compose3d
        x, y, z, w = np.asarray(orientation).tolist()
        conjugate = [x * -1.0, y * -1.0, z * -1.0, w * 1.0]  # quaternion_conjugate's product, signed zeros included
        rx, ry, rz = _rotate(conjugate, np.asarray(position).tolist())
        return np.array([-rx, -ry, -rz]), _canonical(conjugate)
    conjugate = quaternion_conjugate(orientation)
    return -quaternion_rotate(conjugate, position), canonical(conjugate)


# One pose in Python floats: quaternion_rotate, quaternion_multiply and canonical written out in the same
# operations and order as their numpy expressions, so the same bits without numpy's cost per call on (3,) and (4,)
# arrays. canonical's norm: numpy's add.reduce over four values sums them in order, ((a + b) + c) + d (the test
# holds both paths to the bit on random poses).
def one_float_pose(position: Any, orientation: Any) -> bool:
    """One pose as the readers give it: float64 arrays (3,) and (4,)."""
    return (
        isinstance(position, np.ndarray)
        and isinstance(orientation, np.ndarray)
        and position.dtype == orientation.dtype == np.float64
        and position.shape == (3,)
        and orientation.shape == (4,)
    )


def _rotate(q: list[float], v: list[float]) -> tuple[float, float, float]:
    x, y, z, w = q
    vx, vy, vz = v
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return (
        vx + 2.0 * (w * cx + y * cz - z * cy),
        vy + 2.0 * (w * cy + z * cx - x * cz),
        vz + 2.0 * (w * cz + x * cy - y * cx),
    )


def _multiply(a: list[float], b: list[float]) -> list[float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def _canonical(q: list[float]) -> np.ndarray:
    x, y, z, w = q
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0:  # numpy's 0 / 0: NaN (with its warning), where Python raises
        return canonical(np.array(q))
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([-x, -y, -z, -w] if w < 0.0 else [x, y, z, w])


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

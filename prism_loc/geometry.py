"""Small rigid-body helpers on arrays: planar poses (x, y, yaw) and quaternions (x, y, z, w).

Planar poses are arrays of shape (..., 3) in m, m, rad. `compose(a, b)` is a * b, the pose b given in
frame a expressed in a's parent frame (Thrun et al. sec. 5.4 writes the same with the "oplus" operator).
"""

from __future__ import annotations

import math

import numpy as np

from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.geometry_numba")


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (+) b for planar poses, broadcasting over leading axes."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape == b.shape == (3,):  # two poses: the same operations on Python floats (Python's float % is
        # numpy's remainder: fmod, then the divisor's sign), without numpy's per-call cost (issue 22)
        (ax, ay, at), (bx, by, bt) = a.tolist(), b.tolist()
        c, s = math.cos(at), math.sin(at)
        return np.array([ax + c * bx - s * by, ay + s * bx + c * by, (at + bt + math.pi) % (2.0 * math.pi) - math.pi])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def compose_each(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """compose(a, b) of poses a (N, 3) and one pose b (3,), the same bytes: by numba (`geometry_numba`, one pass,
    numpy's sines and cosines) where it imports and a is float64, else compose itself (issue 22: every update)."""
    a = np.asarray(a)
    b = np.asarray(b, dtype=float)
    kernels = _switch.kernels()
    if kernels is None or a.dtype != np.float64 or a.ndim != 2 or a.shape[1] != 3 or b.shape != (3,):
        return compose(a, b)
    return kernels.compose_each(a, np.cos(a[..., 2]), np.sin(a[..., 2]), b)


def inverse(a: np.ndarray) -> np.ndarray:
    """The planar pose b with a (+) b = identity."""
    a = np.asarray(a, dtype=float)
    if a.shape == (3,):  # one pose: as in compose, the same operations on Python floats
        ax, ay, at = a.tolist()
        c, s = math.cos(at), math.sin(at)
        return np.array([-c * ax - s * ay, s * ax - c * ay, (-at + math.pi) % (2.0 * math.pi) - math.pi])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The pose of b in frame a: inverse(a) (+) b."""
    return compose(inverse(a), b)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 2) points given in the frame `pose` (3,), expressed in its parent frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return points @ rot.T + pose[:2]


def yaw_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Yaw (rad) of quaternion(s) (..., 4) xyzw, the z of the ZYX Euler angles."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):  # one: the same operations on Python floats, without numpy's per-call cost (issue 22)
        x, y, z, w = q.tolist()
        return np.float64(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: np.ndarray | float) -> np.ndarray:
    """(..., 4) xyzw quaternion(s) of a rotation by `yaw` about z."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def rpy_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(3,) roll pitch yaw (rad) of R = Rz(yaw) Ry(pitch) Rx(roll) (ROS fixed-axis rpy) for q x y z w."""
    x, y, z, w = np.asarray(q, dtype=float)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(4,) x y z w of R = Rz(yaw) Ry(pitch) Rx(roll) (tf2 setRPY)."""
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of unit quaternions (..., 4) xyzw."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of xyzw quaternions."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    # Indexing, not np.moveaxis: this runs on tiny arrays at every TF lookup, where call overhead dominates.
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw conjugate: the inverse rotation of unit quaternions."""
    return np.asarray(q, dtype=float) * np.array([-1.0, -1.0, -1.0, 1.0])


def quaternion_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors v rotated by unit quaternions q (..., 4) xyzw, broadcasting.

    v' = v + 2 w (u x v) + 2 u x (u x v) with u = (x, y, z): q v q* expanded (Sola 2017, eq. 108).
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # c = u x v written out (np.cross costs ~50 us per call on small arrays)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return np.stack(
        [
            vx + 2.0 * (w * cx + y * cz - z * cy),
            vy + 2.0 * (w * cy + z * cx - x * cz),
            vz + 2.0 * (w * cz + x * cy - y * cx),
        ],
        axis=-1,
    )


def quaternion_slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation from q0 (s = 0) to q1 (s = 1), (..., 4) xyzw, along the shorter arc.

    Shoemake 1985; q1 is negated when q0 . q1 < 0 (q and -q are the same rotation). Below 1e-6 rad of
    half-angle the weights fall back to linear ones, which agree to float precision there.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    s = np.asarray(s, dtype=float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-6
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    w1 = np.where(small, s, np.sin(s * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)

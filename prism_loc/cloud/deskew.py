"""Motion compensation ("deskewing") of a lidar sweep: every point moved to the sensor frame at the stamp.

A spinning lidar takes its points over a sweep (about 0.1 s) while the robot moves; point i, measured in
the sensor frame at time `stamp + times[i]`, is re-expressed in the sensor frame at `stamp`:

    p_stamp = T(stamp)^-1 T(stamp + t_i) p_i

where T(t) is the sensor's pose at time t in any fixed frame (odom, or the sensor at some instant). The
motion is a `PoseInterpolator`; two are provided:
- `ConstantTwist(linear, angular)`: constant body-frame velocity, T(t) = exp(t [v, w]) on SE(3), exact for
  a robot driving at v and turning at w (a circular arc); what fusion3d's IMU propagation or a last
  velocity estimate gives over one sweep.
- `PoseTrack(times, positions, quaternions)`: poses sampled in time (two odometry poses bracketing the
  sweep from the TF buffer, or IMU-propagated poses), interpolated per point: slerp for the rotation, lerp
  for the position, extrapolated from the end segments beyond the first and last sample.
Any callable with the same signature works (ndt3d will wrap `TfBuffer.lookup`).

The motion is evaluated once per distinct point time (an Ouster sweep has 1024 columns for 131,072 points),
then applied to all points in one vectorised product. Under a `ConstantTwist`, with numba, `deskew_numba` forms
the same numbers in two compiled passes (~4x faster on fusion3d's 1,600-point sweeps) when its probe finds it
gives numpy's bits here; `use_numba(False)` forces numpy, the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from prism_loc.geometry import quaternion_slerp, quaternion_to_matrix
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.cloud.deskew_numba")
# use_numba(True): a ConstantTwist's deskew by deskew_numba where it matches numpy here (the default); False: numpy
use_numba = _switch.use


class PoseInterpolator(Protocol):
    """The sensor's pose at given times, in one fixed frame.

    `__call__(times)`: times (K,) float64 s -> (R (K, 3, 3), t (K, 3) m), the rotation and position of the
    sensor frame at each time. Only relative poses matter to `deskew`, so the fixed frame is free.
    """

    def __call__(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def _skew(v: np.ndarray) -> np.ndarray:
    """(K, 3, 3) cross-product matrices [v]x of (K, 3) vectors."""
    k = np.zeros((len(v), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return k


def se3_exp(rho: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """exp of twists (rho (K, 3) translation part, phi (K, 3) rotation vector) -> (R (K, 3, 3), t (K, 3)).

    R = I + a [phi]x + b [phi]x^2, t = (I + b [phi]x + c [phi]x^2) rho, with theta = |phi|,
    a = sin(theta)/theta, b = (1 - cos(theta))/theta^2, c = (theta - sin(theta))/theta^3 (Sola, Deray and
    Atchuthan 2018, "A micro Lie theory", appendix D: Exp and V of SE(3)). Below 1e-4 rad the Taylor series to theta^4 is used, where it
    agrees with the closed forms to double precision.
    """
    rho, phi = np.asarray(rho, dtype=float), np.asarray(phi, dtype=float)
    theta2 = np.sum(phi * phi, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - theta2 / 120.0 + theta2**2 / 5040.0, (safe - np.sin(safe)) / safe**3)
    k = _skew(phi)
    k2 = k @ k
    eye = np.eye(3)
    rotation = eye + a[:, None, None] * k + b[:, None, None] * k2
    v = eye + b[:, None, None] * k + c[:, None, None] * k2
    return rotation, np.einsum("kij,kj->ki", v, rho)


@dataclass(frozen=True)
class ConstantTwist:
    """Constant velocity in the sensor frame: linear (3,) m/s, angular (3,) rad/s; T(t) = exp(t [v, w])."""

    linear: np.ndarray
    angular: np.ndarray

    def __call__(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(times, dtype=float).reshape(-1, 1)
        return se3_exp(t * np.asarray(self.linear, dtype=float), t * np.asarray(self.angular, dtype=float))


@dataclass(frozen=True)
class PoseTrack:
    """Poses at increasing times: times (K,) s, positions (K, 3) m, quaternions (K, 4) xyzw, K >= 1.

    Between samples: lerp of the position, slerp of the rotation (exact for constant velocity in the fixed
    frame and a constant rotation rate about a fixed axis); outside, the first or last segment continued.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float).reshape(-1)
        positions = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        quaternions = np.asarray(self.quaternions, dtype=float).reshape(-1, 4)
        if not (len(times) == len(positions) == len(quaternions) >= 1):
            raise ValueError(
                f"PoseTrack: {len(times)} times, {len(positions)} positions, {len(quaternions)} quaternions"
            )
        if not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0.0)):
            raise ValueError("PoseTrack: times must be finite and strictly increasing")
        norms = np.linalg.norm(quaternions, axis=1, keepdims=True)
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(quaternions)) and np.all(norms > 0.0)):
            raise ValueError("PoseTrack: positions and quaternions must be finite, quaternions non-zero")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "quaternions", quaternions / norms)

    def __call__(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(times, dtype=float).reshape(-1)
        if len(self.times) == 1:
            return np.repeat(quaternion_to_matrix(self.quaternions), len(t), axis=0), np.repeat(
                self.positions, len(t), 0
            )
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        s = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        position = self.positions[i] + s[:, None] * (self.positions[i + 1] - self.positions[i])
        rotation = quaternion_to_matrix(quaternion_slerp(self.quaternions[i], self.quaternions[i + 1], s))
        return rotation, position


def deskew(points: np.ndarray, times: np.ndarray, motion: PoseInterpolator, stamp: float = 0.0) -> np.ndarray:
    """points (M, 3) m in the sensor frame, each at time `stamp + times` (times (M,) s relative to the stamp)
    -> (M, 3) in the sensor frame at `stamp`; float32 in, float32 out (computed in float64).

    `motion` is evaluated at `stamp + times` and at `stamp`, in its own clock: pass the cloud's stamp for a
    PoseTrack of log-stamped poses; a ConstantTwist does not depend on it.
    """
    points = np.asarray(points)
    times = np.asarray(times, dtype=float).reshape(-1)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) != len(times):
        raise ValueError(f"deskew: points {points.shape} and times {times.shape} must be (M, 3) and (M,)")
    if not np.all(np.isfinite(times)):
        raise ValueError("deskew: times must be finite")
    out_dtype = points.dtype if np.issubdtype(points.dtype, np.floating) else np.float64
    if len(points) == 0:
        return points.astype(out_dtype)
    kernels = _switch.kernels() if type(motion) is ConstantTwist else None
    if kernels is not None and kernels.matches_numpy():
        moved = kernels.deskew_constant_twist(points, times, motion.linear, motion.angular, float(stamp))
    else:
        moved = moved_points(points, times, motion, stamp)
    return moved.astype(out_dtype)


def moved_points(points: np.ndarray, times: np.ndarray, motion: PoseInterpolator, stamp: float) -> np.ndarray:
    """(M, 3) float64: `deskew` by numpy, before its cast to the points' dtype (checked, non-empty arguments)."""
    unique, inverse = np.unique(times, return_inverse=True)
    rotation, position = motion(stamp + unique)
    r0, p0 = motion(np.array([float(stamp)]))
    r0t = r0[0].T
    rel_rotation = r0t @ np.asarray(rotation, dtype=float)  # (U, 3, 3): sensor at t_i in the sensor at stamp
    rel_position = (np.asarray(position, dtype=float) - p0[0]) @ r0t.T  # (U, 3)
    return np.einsum("mij,mj->mi", rel_rotation[inverse], points.astype(float)) + rel_position[inverse]

"""Measurement models of the ESKF: residual r = y - h(x) and Jacobian H = dh / d(dx) (m, 15) at the nominal state.

Solà 2017 sec. 6.1.1: H = Hx X_dx, the Jacobian with respect to the true state times that of the true state with
respect to the error state (eqs. 278-280); for the models here it is written directly in the error state, using
R Exp(dtheta) ~ R (I + [dtheta]x) (eq. 184 to first order) for the local orientation error.

- `point_measurement`: the world position of a point fixed in the body, e.g. a GNSS antenna at lever arm l:
  h = p + R l, H = [I, 0, -R [l]x, 0, 0].
- `pose_measurement`: the pose of a frame fixed in the body at (t, q_bs), e.g. base_link from NDT registration:
  position p + R t as above; orientation q * q_bs, residual Log((q q_bs)^-1 q_meas) (Solà eq. 105), whose Jacobian in
  dtheta is R_bs^T since q Exp(dtheta) q_bs = q q_bs Exp(R_bs^T dtheta) (eq. 186).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.fusion3d.eskf import DP, DTH, ERROR_DIM, NominalState
from prism_loc.fusion3d.so3 import log_quaternion, rotation_matrix, skew
from prism_loc.geometry import quaternion_conjugate, quaternion_multiply, quaternion_rotate

IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Measurement:
    """What `Eskf.update` takes: r (m,), H (m, 15), R (m, m)."""

    residual: np.ndarray
    jacobian: np.ndarray
    noise: np.ndarray


def point_measurement(
    state: NominalState, lever_arm: np.ndarray, measured: np.ndarray, covariance: np.ndarray
) -> Measurement:
    """The world position `measured` (3,) m of the point at `lever_arm` (3,) m in the body, covariance (3, 3) m^2."""
    lever_arm = np.asarray(lever_arm, dtype=float)
    r = rotation_matrix(state.q)
    predicted = state.p + r @ lever_arm
    h = np.zeros((3, ERROR_DIM))
    h[:, DP] = np.eye(3)
    h[:, DTH] = -r @ skew(lever_arm)  # d(R Exp(dtheta) l) = -R [l]x dtheta
    return Measurement(np.asarray(measured, dtype=float) - predicted, h, np.asarray(covariance, dtype=float))


def pose_measurement(
    state: NominalState,
    measured_position: np.ndarray,
    measured_orientation: np.ndarray,
    covariance: np.ndarray,
    offset_translation: np.ndarray | None = None,
    offset_rotation: np.ndarray | None = None,
) -> Measurement:
    """The world pose (position (3,), orientation (4,) x y z w) of the frame at the offset (t, q_bs) in the body.

    `covariance` (6, 6) is over the position (m) and the measured frame's local rotation vector (rad): the error of
    q_meas as q_meas = q_true Exp(e). The residual's rotation part is Log((q q_bs)^-1 q_meas) (3,), in [0, pi].
    """
    t = np.zeros(3) if offset_translation is None else np.asarray(offset_translation, dtype=float)
    q_bs = IDENTITY_QUATERNION if offset_rotation is None else np.asarray(offset_rotation, dtype=float)
    position = point_measurement(state, t, measured_position, np.zeros((3, 3)))
    predicted_q = quaternion_multiply(state.q, q_bs)
    q_meas = np.asarray(measured_orientation, dtype=float)
    rotation_residual = log_quaternion(quaternion_multiply(quaternion_conjugate(predicted_q), q_meas))
    h = np.zeros((6, ERROR_DIM))
    h[0:3] = position.jacobian
    h[3:6, DTH] = rotation_matrix(q_bs).T
    residual = np.concatenate([position.residual, rotation_residual])
    return Measurement(residual, h, np.asarray(covariance, dtype=float).reshape(6, 6))


def body_pose_of(state: NominalState, offset_translation: np.ndarray, offset_rotation: np.ndarray) -> tuple:
    """(position (3,), orientation (4,)) in the world of the frame at (t, q_bs) in the body: p + R t, q q_bs."""
    position = state.p + quaternion_rotate(state.q, np.asarray(offset_translation, dtype=float))
    orientation = quaternion_multiply(state.q, np.asarray(offset_rotation, dtype=float))
    return position, orientation / np.linalg.norm(orientation)

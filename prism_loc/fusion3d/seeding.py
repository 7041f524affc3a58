"""The ESKF seeded from the parameters: its IMU noise, its first state and covariance from the initializer's
`InitialState` (base_link's pose, carried to the IMU body by the mount), and a running filter moved to an initial pose.
"""

from __future__ import annotations

import numpy as np

from prism_loc.fusion3d.eskf import DAB, DP, DTH, DV, DWB, ERROR_DIM, Eskf, ImuNoise, NominalState
from prism_loc.fusion3d.frames import Mount, base_position_orientation
from prism_loc.fusion3d.initialization import InitialState
from prism_loc.fusion3d.measurements import body_pose_of
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import rotation_matrix
from prism_loc.geometry import quaternion_from_rpy, quaternion_multiply, rpy_from_quaternion


def imu_noise(p: Fusion3dParams) -> ImuNoise:
    return ImuNoise(
        p.accel_noise_density, p.gyro_noise_density, p.accel_bias_random_walk, p.gyro_bias_random_walk, p.gyro_turn_std,
        p.accel_turn_std,
    )  # fmt: skip


def prior_variance(p: Fusion3dParams) -> np.ndarray:
    """(ERROR_DIM,) the initial_* variances: the first covariance's diagonal without a start's own numbers."""
    sd = np.zeros(ERROR_DIM)
    sd[DP] = p.initial_position_std
    sd[DV] = p.initial_velocity_std
    sd[DTH] = [p.initial_roll_pitch_std, p.initial_roll_pitch_std, p.initial_yaw_std]
    sd[DAB] = p.initial_accel_bias_std
    sd[DWB] = p.initial_gyro_bias_std
    return sd**2


def initial_filter(start: InitialState, mount: Mount, p: Fusion3dParams) -> Eskf:
    """The filter at `start`: the IMU body's state, its covariance from the initial_* standard deviations (the
    start's own for velocity, yaw and a fix's position when it has them)."""
    t_bi, q_bi = mount
    # The IMU body's pose from base_link's: p_i = p_b + R_wb t_bi, q_wi = q_wb q_bi.
    p_i, q_i = body_pose_of(NominalState(p=start.position, q=start.orientation), t_bi, q_bi)
    state = NominalState(p=p_i, v=start.velocity, q=q_i, gyro_bias=start.gyro_bias)
    variance = prior_variance(p)
    # A velocity from the fixes comes with its own std (a zero guess takes initial_velocity_std).
    if start.velocity_std is not None:
        variance[DV] = start.velocity_std**2
    # Local dtheta of the IMU ~ base_link's roll, pitch, yaw errors for a near-level mount (first order).
    if start.yaw_std is not None:
        variance[8] = max(start.yaw_std, 1e-3) ** 2
    covariance = np.diag(variance)
    if start.position_covariance is not None:  # the fix the position came from
        covariance[DP, DP] = start.position_covariance
    return Eskf(state, covariance, imu_noise(p), p.gravity)


def reseed(filt: Eskf, mount: Mount, x: float, y: float, yaw: float, p: Fusion3dParams) -> None:
    """Move a running filter's base_link to (x, y, yaw) m, rad: the state turned about the world's z (velocity with
    it) and shifted; the position and yaw covariance reset to initial_position_std / initial_yaw_std, uncorrelated."""
    position, orientation = base_position_orientation(filt, mount)
    turn = quaternion_from_rpy(0.0, 0.0, yaw - float(rpy_from_quaternion(orientation)[2]))
    rz = rotation_matrix(turn)
    filt.x.q = quaternion_multiply(turn, filt.x.q)
    filt.x.q /= np.linalg.norm(filt.x.q)
    filt.x.v = rz @ filt.x.v
    # the IMU body moves with base_link about base_link's (new) position
    filt.x.p = np.array([x, y, position[2]]) + rz @ (filt.x.p - position)
    pos_yaw = [0, 1, 2, 8]  # dp and the local dtheta_z (~ yaw for a near-level IMU)
    filt.P[pos_yaw, :] = 0.0
    filt.P[:, pos_yaw] = 0.0
    filt.P[DP, DP] = np.eye(3) * p.initial_position_std**2
    filt.P[8, 8] = p.initial_yaw_std**2

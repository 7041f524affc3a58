"""Odometry motion models: move every particle by the odometry delta, with noise (Thrun et al. table 5.6).

Both follow nav2_amcl's plugins line by line (nav2_amcl/src/motion_model/differential_motion_model.cpp and
omni_motion_model.cpp), vectorised over particles. The alphas are variance factors (a std is the square root
of alpha times a squared motion), so with every alpha at zero the models move particles exactly.

Contract (a `MotionModel`): `sample(poses (N, 3), old_odom (3,), new_odom (3,), rng) -> (N, 3)`, where the
odometry poses are odom -> base at the previous and the current filter update. The models take their alphas as
plain numbers; `make_motion_model` builds the one a backend's parameters name (their fields are declared by
`prism_loc.mcl.params`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from prism_loc.geometry import wrap_angle
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.mcl.motion_numba")

# nav2 skips the bearing of the motion below this translation (in-place rotation), m.
MIN_TRANSLATION_FOR_BEARING = 0.01


class MotionModel(Protocol):
    """Samples x_t ~ p(x_t | u_t, x_(t-1)) for all particles at once (Thrun et al. sec. 5.4)."""

    def sample(
        self, poses: np.ndarray, old_odom: np.ndarray, new_odom: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray: ...


class MotionParams(Protocol):
    """The motion fields of a backend's parameter set (declared by `prism_loc.mcl.params`): nav2's alpha1 .. 5."""

    robot_model_type: str  # "differential" or "omnidirectional"
    rot_noise_from_rot: float
    rot_noise_from_trans: float
    trans_noise_from_trans: float
    trans_noise_from_rot: float
    strafe_noise_from_trans: float


def make_motion_model(params: MotionParams) -> MotionModel:
    """The model named by `params.robot_model_type`, with nav2's alpha1 .. alpha5."""
    a1, a2, a3, a4 = (
        params.rot_noise_from_rot,
        params.rot_noise_from_trans,
        params.trans_noise_from_trans,
        params.trans_noise_from_rot,
    )
    if params.robot_model_type == "omnidirectional":
        return OmniMotionModel(a1, a2, a3, a4, params.strafe_noise_from_trans)
    return DifferentialMotionModel(a1, a2, a3, a4)


def odometry_delta(old_odom: np.ndarray, new_odom: np.ndarray) -> np.ndarray:
    """(3,) nav2's delta: the odom-frame difference of positions and the wrapped yaw difference."""
    d = np.asarray(new_odom, dtype=float) - np.asarray(old_odom, dtype=float)
    d[2] = wrap_angle(d[2])
    return d


def _fold_direction(angle: float) -> float:
    """|angle| folded so backward motion counts like forward motion (nav2's delta_rot*_noise)."""
    return min(abs(_wrap_float(angle)), abs(_wrap_float(angle - np.pi)))


def _wrap_float(angle: float) -> float:
    """wrap_angle of one Python float on Python floats: Python's float % is numpy's remainder (fmod, then the
    divisor's sign), so the same bits without numpy's per-call cost (issue 22: four a motion update)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class DifferentialMotionModel:
    """sample_motion_model_odometry: rotate, translate, rotate (Thrun et al. table 5.6)."""

    def __init__(self, alpha1: float, alpha2: float, alpha3: float, alpha4: float) -> None:
        self.alpha1, self.alpha2, self.alpha3, self.alpha4 = alpha1, alpha2, alpha3, alpha4

    def sample(
        self, poses: np.ndarray, old_odom: np.ndarray, new_odom: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        old_odom = np.asarray(old_odom, dtype=float)
        delta = odometry_delta(old_odom, new_odom)
        trans = float(np.hypot(delta[0], delta[1]))
        rot1 = (
            0.0
            if trans < MIN_TRANSLATION_FOR_BEARING
            else float(wrap_angle(np.arctan2(delta[1], delta[0]) - old_odom[2]))
        )
        rot2 = float(wrap_angle(delta[2] - rot1))
        rot1_n, rot2_n = _fold_direction(rot1), _fold_direction(rot2)
        std_rot1 = np.sqrt(self.alpha1 * rot1_n**2 + self.alpha2 * trans**2)
        std_trans = np.sqrt(self.alpha3 * trans**2 + self.alpha4 * rot1_n**2 + self.alpha4 * rot2_n**2)
        std_rot2 = np.sqrt(self.alpha1 * rot2_n**2 + self.alpha2 * trans**2)
        noise = rng.standard_normal((3, len(poses)))
        rot1_hat = rot1 - std_rot1 * noise[0]
        heading = poses[:, 2] + rot1_hat
        kernels = _switch.kernels()
        if kernels is not None and poses.dtype == np.float64 and poses.ndim == 2 and poses.shape[1] == 3:
            # the rest in one numba pass (`motion_numba`, the same bytes), numpy's cosines and sines passed in
            cos_h, sin_h = np.cos(heading), np.sin(heading)
            return kernels.differential_move(poses, heading, cos_h, sin_h, noise, trans, rot2, std_trans, std_rot2)
        trans_hat = trans - std_trans * noise[1]
        rot2_hat = rot2 - std_rot2 * noise[2]
        out = np.empty_like(poses, dtype=float)
        out[:, 0] = poses[:, 0] + trans_hat * np.cos(heading)
        out[:, 1] = poses[:, 1] + trans_hat * np.sin(heading)
        out[:, 2] = wrap_angle(poses[:, 2] + rot1_hat + rot2_hat)
        return out


class OmniMotionModel:
    """Holonomic base: forward, strafe and rotation noise (nav2's OmniMotionModel)."""

    def __init__(self, alpha1: float, alpha2: float, alpha3: float, alpha4: float, alpha5: float) -> None:
        self.alpha1, self.alpha2, self.alpha3, self.alpha4, self.alpha5 = alpha1, alpha2, alpha3, alpha4, alpha5

    def sample(
        self, poses: np.ndarray, old_odom: np.ndarray, new_odom: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        old_odom = np.asarray(old_odom, dtype=float)
        delta = odometry_delta(old_odom, new_odom)
        trans = float(np.hypot(delta[0], delta[1]))
        rot = float(delta[2])
        std_trans = np.sqrt(self.alpha3 * trans**2 + self.alpha4 * rot**2)
        std_rot = np.sqrt(self.alpha1 * rot**2 + self.alpha2 * trans**2)
        std_strafe = np.sqrt(self.alpha4 * rot**2 + self.alpha5 * trans**2)
        # The direction of motion relative to the robot, re-applied in each particle's heading.
        bearing = wrap_angle(np.arctan2(delta[1], delta[0]) - old_odom[2]) + poses[:, 2]
        c, s = np.cos(bearing), np.sin(bearing)
        noise = rng.standard_normal((3, len(poses)))
        trans_hat = trans + std_trans * noise[0]
        rot_hat = rot + std_rot * noise[1]
        strafe_hat = std_strafe * noise[2]
        out = np.empty_like(poses, dtype=float)
        out[:, 0] = poses[:, 0] + trans_hat * c + strafe_hat * s
        out[:, 1] = poses[:, 1] + trans_hat * s - strafe_hat * c
        out[:, 2] = wrap_angle(poses[:, 2] + rot_hat)
        return out

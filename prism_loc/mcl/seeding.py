"""Particle clouds from a pose and its covariance (an initial pose, relocalization hypotheses)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from prism_loc.errors import UserError
from prism_loc.geometry import wrap_angle


def gaussian_particles(mean: np.ndarray, covariance: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) poses from N(mean, covariance) via its eigen-decomposition (nav2 pf_pdf_gaussian_sample)."""
    values, vectors = np.linalg.eigh(covariance)
    draws = rng.standard_normal((count, 3)) * np.sqrt(np.maximum(values, 0.0))
    poses = np.asarray(mean, dtype=float) + draws @ vectors.T
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses


def planar_covariance(covariance: np.ndarray) -> np.ndarray:
    """(3, 3) over x, y, yaw from a (3, 3) or a ROS (6, 6) covariance (x, y, z, roll, pitch, yaw)."""
    cov = np.asarray(covariance, dtype=float)
    if cov.shape == (6, 6):
        keep = [0, 1, 5]
        cov = cov[np.ix_(keep, keep)]
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        raise UserError(f"initial pose: covariance must be finite 3x3 (x, y, yaw) or 6x6, got shape {cov.shape}")
    return cov


class InitialPoseParams(Protocol):
    """The fields `initial_pose` and `initial_covariance` read (declared by `prism_loc.mcl.params`)."""

    initial_pose_x: float
    initial_pose_y: float
    initial_pose_yaw: float
    initial_std_x: float
    initial_std_y: float
    initial_std_yaw: float


def initial_pose(params: InitialPoseParams) -> np.ndarray:
    """(3,) x, y, yaw of the parameters' initial pose (`set_initial_pose`)."""
    return np.array([params.initial_pose_x, params.initial_pose_y, params.initial_pose_yaw])


def initial_covariance(params: InitialPoseParams) -> np.ndarray:
    """(3, 3) diagonal over x, y, yaw of the cloud drawn at an initial pose given without a covariance."""
    return np.diag([params.initial_std_x**2, params.initial_std_y**2, params.initial_std_yaw**2])


def finite_pose(pose: np.ndarray, context: str) -> np.ndarray:
    """`pose` as a (3,) float array; a `UserError` starting with `context` when it is not finite."""
    pose = np.asarray(pose, dtype=float).reshape(3)
    if not np.all(np.isfinite(pose)):
        raise UserError(f"{context}: pose {pose.tolist()}; expected finite x, y (m) and yaw (rad)")
    return pose

"""Particle clouds from a pose and its covariance (an initial pose, relocalization hypotheses)."""

from __future__ import annotations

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

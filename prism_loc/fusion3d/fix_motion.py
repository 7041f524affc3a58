"""Motion before the start, from the first GNSS fixes: whether the antenna moved, and its velocity now.

The IMU alone cannot tell a steady drive from rest: at constant speed and turn rate its samples spread as little as
at rest (the issue's 1.6 m/s drive turning at -0.085 rad/s passed the still test, and its turn rate became a gyro
bias of 16 sigma). The fixes can: their least-squares velocity over the still window, against its own covariance.

- Velocity (`fix_velocity`): a least-squares polynomial through the fixes of the last VELOCITY_WINDOW s, its slope
  at the latest fix. With MIN_QUADRATIC_FIXES or more over at least MIN_QUADRATIC_SPAN s a quadratic (exact for a
  constant acceleration); its covariance sigma^2 (A^T A)^-1 from the fixes' own variance (RTK at 5 Hz over 1 s, 2 cm:
  0.085 m/s). With fewer, the line through the latest two (a 1 Hz receiver), whose slope is the mean velocity
  between them, half their interval before the latest one: an acceleration of TRACK_ACCELERATION m/s^2 moves the
  velocity now by that much more (at 1 Hz and 0.3 m fixes: 0.42 and 1.0 m/s, not the 7 m/s of a zero velocity for a
  car moving).
- Moving (`moved`): the mean velocity over the window's fixes (`mean_velocity`, the slope of a line through all of
  them, covariance sigma^2 / sum (t - mean t)^2: whether it moved at all, not how fast it goes now) has a horizontal
  squared Mahalanobis distance from zero beyond the chi-square 0.999 quantile with 2 degrees of freedom (13.8): four
  RTK fixes over 0.6 s tell 0.15 m/s from rest; 2 m fixes cannot, and then the IMU decides alone, as before.
- Gravity in motion (`gravity_in_motion`): driving steadily, the accelerometer reads f = a - g with the centripetal
  a = w x v (body frame; Groves 2013 eq. 2.136 without the transport and earth rates); for a forward drive of base_link
  (x forward, no side slip: the GNSS track's yaw assumes the same) v = (speed, 0, 0), so f - w x v is the specific
  force of rest, whose direction gives roll and pitch (initialization.roll_pitch_from_gravity). An along-track
  acceleration a_t is left in it: a pitch error of a_t / g (0.01 rad at 0.1 m/s^2, within initial_roll_pitch_std).
  Not taken out with the fixes' own acceleration: a quadratic through the 6 RTK fixes (2 cm) of a 1 s window has an
  acceleration std of 0.16 m/s^2 (2 sigma (A^T A)^-1_00^1/2), a pitch error of 0.017 rad, more than it would remove
  below 0.16 m/s^2.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from prism_loc.fusion3d.gate import chi_square_threshold

VELOCITY_WINDOW = 2.0  # s of fixes before the latest in the fit
MIN_QUADRATIC_FIXES = 5
MIN_QUADRATIC_SPAN = 0.75  # s: a quadratic over less is noisier than the acceleration term it removes (5 Hz: 4 gaps)
# m/s^2, the acceleration a road vehicle or robot may hold (a car's gentle braking / accelerating): how far the
# velocity at the latest fix may be from a line fit's mean velocity, per second between them
TRACK_ACCELERATION = 2.0
MOVING_PROBABILITY = 0.999  # the quantile beyond which the fixes' velocity is not rest


def fix_velocity(
    stamps: Sequence[float], positions: Sequence[np.ndarray], variances: Sequence[float]
) -> tuple[np.ndarray, np.ndarray] | None:
    """((3,) m/s at the latest fix, (3, 3) its covariance m^2/s^2) from fixes (stamp s, ENU (3,) m, per-axis variance
    m^2, the mean of the fix covariance's horizontal diagonal) of the last VELOCITY_WINDOW s; None with fewer than
    two fixes or no time between them."""
    t = np.asarray(stamps, dtype=float)
    if len(t) < 2:
        return None
    p, var = np.asarray(positions, dtype=float).reshape(-1, 3), np.asarray(variances, dtype=float)
    keep = np.flatnonzero(t >= t[-1] - VELOCITY_WINDOW)
    quadratic = len(keep) >= MIN_QUADRATIC_FIXES and np.ptp(t[keep]) >= MIN_QUADRATIC_SPAN
    if not quadratic:  # the latest two: a longer line would only move its mean velocity further back
        keep = keep[-2:]
    t, p, variance = t[keep] - t[-1], p[keep], float(np.mean(var[keep]))
    if len(t) < 2 or np.ptp(t) <= 0.0:
        return None
    design = np.stack([t**2, t, np.ones_like(t)] if quadratic else [t, np.ones_like(t)], axis=1)
    coeffs, *_ = np.linalg.lstsq(design, p, rcond=None)
    slope_var = variance * float(np.linalg.inv(design.T @ design)[-2, -2])  # the t row's: sigma^2 (A^T A)^-1
    if not quadratic:  # the line's slope is the velocity at the fixes' mean time, -mean(t) before the latest
        slope_var += (TRACK_ACCELERATION * float(-t.mean())) ** 2
    return coeffs[-2].copy(), np.eye(3) * slope_var


def mean_velocity(
    stamps: Sequence[float], positions: Sequence[np.ndarray], variances: Sequence[float]
) -> tuple[np.ndarray, np.ndarray] | None:
    """((3,) m/s, (3, 3) m^2/s^2) the slope of a least-squares line through the fixes and its covariance; None with
    fewer than two or no time between them."""
    t = np.asarray(stamps, dtype=float)
    if len(t) < 2 or np.ptp(t) <= 0.0:
        return None
    design = np.stack([t - t.mean(), np.ones_like(t)], axis=1)
    coeffs, *_ = np.linalg.lstsq(design, np.asarray(positions, dtype=float).reshape(-1, 3), rcond=None)
    variance = float(np.mean(variances)) / float(np.sum((t - t.mean()) ** 2))
    return coeffs[0].copy(), np.eye(3) * variance


def moved(velocity: tuple[np.ndarray, np.ndarray] | None) -> bool:
    """True when the fit's horizontal velocity is not rest at MOVING_PROBABILITY (see the module docstring)."""
    if velocity is None:
        return False
    v, cov = velocity
    d2 = float(v[:2] @ np.linalg.solve(cov[:2, :2], v[:2]))
    return d2 > chi_square_threshold(2, MOVING_PROBABILITY)


def gravity_in_motion(specific_force: np.ndarray, rate: np.ndarray, speed: float) -> np.ndarray:
    """(3,) the specific force of rest, base_link, from the mean one (3,) m/s^2 and rate (3,) rad/s of a steady
    forward drive at `speed` m/s (see the module docstring)."""
    return np.asarray(specific_force, dtype=float) - np.cross(rate, np.array([speed, 0.0, 0.0]))

"""SO(3) on arrays for the ESKF: skew, Exp / Log between rotation vectors and quaternions (x y z w), the right Jacobian.

Solà 2017, "Quaternion kinematics for the error-state Kalman filter" (arXiv:1711.02508): the exponential map of a
rotation vector phi = u * theta is q = [u sin(theta / 2), cos(theta / 2)] (eq. 101), its rotation matrix is Rodrigues'
formula (eq. 77), Log is the inverse (eq. 105), and the right Jacobian Jr(phi) (eq. 183) maps a small increment of phi
to the local (right) rotation increment: Exp(phi + dphi) ~ Exp(phi) Exp(Jr(phi) dphi) (eq. 185).
Quaternions are stored x y z w (the project's convention); Solà writes w first, the algebra is the same.
"""

from __future__ import annotations

import math

import numpy as np

from prism_loc.geometry import quaternion_multiply

SMALL_ANGLE = 1e-8  # rad; below it the series forms are exact to double precision
JR_SERIES_ANGLE = 1e-5  # rad; below it Jr is its series to second order (the rest, ~t^3 / 24, is below 1e-16)


def skew(v: np.ndarray) -> np.ndarray:
    """(3, 3) [v]x with [v]x w = v x w (Solà eq. 6)."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp_quaternion(phi: np.ndarray) -> np.ndarray:
    """(4,) x y z w of the rotation vector phi (3,) (Solà eq. 101; first order below SMALL_ANGLE, eq. 102)."""
    phi = np.asarray(phi, dtype=float)
    theta = float(np.linalg.norm(phi))
    if theta < SMALL_ANGLE:
        q = np.array([0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 1.0])
        return q / np.linalg.norm(q)
    s = np.sin(0.5 * theta) / theta
    return np.array([phi[0] * s, phi[1] * s, phi[2] * s, np.cos(0.5 * theta)])


def log_quaternion(q: np.ndarray) -> np.ndarray:
    """(3,) rotation vector of the unit quaternion q (4,) x y z w, angle in [0, pi] (Solà eq. 105)."""
    q = np.asarray(q, dtype=float)
    if q[3] < 0.0:  # q and -q are one rotation; the positive-w one has the angle <= pi
        q = -q
    v = q[:3]
    n = float(np.linalg.norm(v))
    if n < SMALL_ANGLE:
        return 2.0 * v / q[3]
    return v * (2.0 * np.arctan2(n, q[3]) / n)


def exp_matrix(phi: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix Exp(phi), Rodrigues' formula (Solà eq. 77)."""
    phi = np.asarray(phi, dtype=float)
    theta = float(np.linalg.norm(phi))
    k = skew(phi)
    if theta < SMALL_ANGLE:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """(3, 3) Jr(phi) = I - (1 - cos t) / t^2 [phi]x + (t - sin t) / t^3 [phi]x^2 (Solà eq. 183)."""
    phi = np.asarray(phi, dtype=float)
    theta = float(np.linalg.norm(phi))
    k = skew(phi)
    if theta < JR_SERIES_ANGLE:  # series: Jr = I - k / 2 + k^2 / 6 + O(t^3)
        return np.eye(3) - 0.5 * k + (k @ k) / 6.0
    return np.eye(3) - ((1.0 - np.cos(theta)) / theta**2) * k + ((theta - np.sin(theta)) / theta**3) * (k @ k)


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) R(q) of a unit quaternion x y z w (world <- body for the filter's q).

    geometry.quaternion_to_matrix's arithmetic on Python floats: the same operations in the same order (the norm's
    sum of squares is sequential there too, numpy's reduction of four numbers), so the same bits, in 1/8 of the
    time of its 13 small-array calls (fusion3d takes ~10 of these per update)."""
    x, y, z, w = (float(c) for c in np.asarray(q, dtype=float).reshape(4))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def box_plus(q: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """q (+) dtheta = q * Exp(dtheta), the local (right) perturbation of Solà sec. 5 / eq. 283, renormalised."""
    out = quaternion_multiply(q, exp_quaternion(dtheta))
    return out / np.linalg.norm(out)

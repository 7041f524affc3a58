"""An optional numba kernel for `Eskf.propagate` over a batch of IMU samples: the samples between two corrections
in one call (issue 22).

numpy's `propagate` is ~40 small-array calls a sample (the rotation, Exp, Jr, the (15, 15) Jacobian, the noise,
Fx P Fx^T), 0.9 ms of CPU a sample on the project's loaded machine: 2.6 s of the 15 s sample at 200 Hz, the largest
part of fusion3d's replay. Here every sample is the same arithmetic in the same order, in one compiled loop.

It mirrors eskf.py (`transition_jacobian`, `nominal_step`, `process_noise`) and so3.py operation by operation, so
that it gives the numpy reference's numbers to the bit on the machine where it was written
(tests/test_fusion3d_propagate_numba.py bounds them in general):
- matrix products are `@`, which numba hands to BLAS (scipy's OpenBLAS) as numpy hands its own to BLAS (numpy's
  OpenBLAS): the same dgemm / dgemv kernels. A hand-written triple loop is not: OpenBLAS accumulates with fused
  multiply-adds, and the last row of a 15 x 15 product in another order;
- norms of vectors are sqrt(v . v) (numpy's `norm` is `sqrt(x.dot(x))`), of a quaternion's rows (`quaternion_to_matrix`)
  the sequential sum numpy's `add.reduce` takes over four terms;
- theta^2 and theta^3 are libm's `pow` with the exponent passed in at run time (`POWERS`): as a literal, LLVM turns
  pow(x, 2) into x * x, which differs from the Python `theta**2` of so3.py in ~1 in 1,000 values;
- constants the numpy side computes in Python (density^2, turn std^2) are computed by the caller the same way.
numba is imported when this module is: import it lazily (`eskf.propagation_kernel`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from prism_loc.fusion3d.so3 import JR_SERIES_ANGLE, SMALL_ANGLE

POWERS = np.array([2.0, 3.0])  # run-time exponents for libm's pow (see the module docstring)


@njit(cache=True)
def _skew(v):
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True)
def _exp_matrix(phi, powers):
    """so3.exp_matrix (Rodrigues, Solà eq. 77)."""
    theta = np.sqrt(np.dot(phi, phi))
    k = _skew(phi)
    if theta < SMALL_ANGLE:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / math.pow(theta, powers[0])) * (k @ k)


@njit(cache=True)
def _right_jacobian(phi, powers):
    """so3.right_jacobian (Solà eq. 183)."""
    theta = np.sqrt(np.dot(phi, phi))
    k = _skew(phi)
    if theta < JR_SERIES_ANGLE:
        return np.eye(3) - 0.5 * k + (k @ k) / 6.0
    a = (1.0 - np.cos(theta)) / math.pow(theta, powers[0])
    b = (theta - np.sin(theta)) / math.pow(theta, powers[1])
    return np.eye(3) - a * k + b * (k @ k)


@njit(cache=True)
def _exp_quaternion(phi):
    """so3.exp_quaternion (Solà eqs. 101, 102)."""
    theta = np.sqrt(np.dot(phi, phi))
    if theta < SMALL_ANGLE:
        q = np.array([0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 1.0])
        return q / np.sqrt(np.dot(q, q))
    s = np.sin(0.5 * theta) / theta
    return np.array([phi[0] * s, phi[1] * s, phi[2] * s, np.cos(0.5 * theta)])


@njit(cache=True)
def _rotation_matrix(q):
    """geometry.quaternion_to_matrix of one quaternion x y z w (normalised first, as there)."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    x, y, z, w = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    out[1, 0], out[1, 1], out[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    out[2, 0], out[2, 1], out[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return out


@njit(cache=True)
def _quaternion_multiply(a, b):
    """geometry.quaternion_multiply (Hamilton product, x y z w)."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


@njit(cache=True)
def propagate_samples(p, v, q, accel_bias, gyro_bias, cov, accels, gyros, dts, gravity, densities_sq, turn_var,
                      powers):  # fmt: skip
    """Propagate p (3,), v (3,), q (4,) and cov (15, 15) in place over the samples accels / gyros (K, 3), dts (K,).

    densities_sq (4,): the squared accel noise, gyro noise, accel bias and gyro bias densities (ImuNoise, in that
    order); turn_var (2,): gyro_turn_std^2, accel_turn_std^2; gravity (3,); powers: POWERS.
    Per sample, as Eskf.propagate: Fx of the pre-step state (transition_jacobian), the mid-point step
    (nominal_step), P <- Fx P Fx^T + Fi Qi Fi^T (process_noise with the body rate), symmetrised.
    """
    for i in range(dts.shape[0]):
        dt = dts[i]
        a = accels[i] - accel_bias
        w = gyros[i] - gyro_bias
        half = 0.5 * dt * w
        w_dt = w * dt
        # transition_jacobian
        r = _rotation_matrix(q)
        r_half = _exp_matrix(half, powers)
        r_mid = r @ r_half
        d_acc_dtheta = -r @ _skew(r_half @ a)
        d_acc_dab = -r_mid
        d_acc_dwb = r_mid @ _skew(a) @ _right_jacobian(half, powers) * (0.5 * dt)
        fx = np.eye(15)
        fx[0:3, 3:6] = np.eye(3) * dt
        pos_factor = 0.5 * dt * dt
        fx[0:3, 6:9] = pos_factor * d_acc_dtheta
        fx[3:6, 6:9] = dt * d_acc_dtheta
        fx[0:3, 9:12] = pos_factor * d_acc_dab
        fx[3:6, 9:12] = dt * d_acc_dab
        fx[0:3, 12:15] = pos_factor * d_acc_dwb
        fx[3:6, 12:15] = dt * d_acc_dwb
        fx[6:9, 6:9] = _exp_matrix(w_dt, powers).T
        fx[6:9, 12:15] = -_right_jacobian(w_dt, powers) * dt
        # nominal_step (r_mid is its rotation too)
        acc = r_mid @ a + gravity
        q_next = _quaternion_multiply(q, _exp_quaternion(w_dt))
        p[:] = p + v * dt + pos_factor * acc
        v[:] = v + acc * dt
        q[:] = q_next / np.sqrt(np.dot(q_next, q_next))
        # process_noise with the rate
        noise = np.zeros((15, 15))
        for block in range(4):
            var = densities_sq[block] * dt
            for k in range(3):
                noise[3 + 3 * block + k, 3 + 3 * block + k] = var
        rate = np.abs(w)
        turn = turn_var[0] * rate * dt
        along = turn_var[1] * np.sqrt(np.dot(rate, rate)) * dt
        for k in range(3):
            noise[6 + k, 6 + k] += turn[k]
            noise[3 + k, 3 + k] += along
        out = fx @ cov @ fx.T + noise
        cov[:, :] = 0.5 * (out + out.T)

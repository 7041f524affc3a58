"""Optional numba kernel for `motion.DifferentialMotionModel.sample`: the particles moved in one pass.

numpy's version makes some 15 passes over (N,) temporaries after the draws (~40 us at 2000 particles, on every
laser2d update, issue 22). Here the draws, the noisy first rotation, the headings and their sines and cosines stay
numpy's (the caller passes them, so their bits are numpy's on every machine) and the rest are sample's float64
operations in its order, without fma (numba contracts nothing by default), and kld_numba.wrap_angle, which is
geometry.wrap_angle bit for bit: the same bytes as the reference (tests/test_mcl_motion.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.mcl.kld_numba import wrap_angle


@njit(cache=True, error_model="numpy")
def differential_move(poses, heading, cos_h, sin_h, noise, trans, rot2, std_trans, std_rot2):
    """(N, 3) poses moved by the noisy translation along `heading` (N,) (the pose's yaw + the noisy first rotation,
    cosines and sines cos_h, sin_h) and the noisy second rotation; noise (3, N) the standard normal draws."""
    n = poses.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        trans_hat = trans - std_trans * noise[1, i]
        out[i, 0] = poses[i, 0] + trans_hat * cos_h[i]
        out[i, 1] = poses[i, 1] + trans_hat * sin_h[i]
        out[i, 2] = wrap_angle(heading[i] + (rot2 - std_rot2 * noise[2, i]))
    return out

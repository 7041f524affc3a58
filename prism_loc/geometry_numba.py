"""Optional numba kernel for `geometry.compose_each`: many planar poses composed with one, in one pass.

numpy's `compose(poses (N, 3), pose (3,))` makes some 15 passes over (N,) temporaries (products, sums, the
remainder of wrap_angle, the stack): ~60 us at N = 1000, on every laser2d update (issue 22). Here the sines and
cosines stay numpy's (the caller passes np.cos / np.sin of the same view, so their bits are numpy's on every
machine) and the rest are compose's float64 operations in its order, without fma (numba contracts nothing by
default), and kld_numba.wrap_angle, which is geometry.wrap_angle bit for bit: the same bytes as the reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.mcl.kld_numba import wrap_angle


@njit(cache=True, error_model="numpy")
def compose_each(a, cos_a, sin_a, b):
    """(N, 3) a[i] (+) b for poses a (N, 3), their headings' cos_a, sin_a (N,) and one pose b (3,)."""
    n = a.shape[0]
    bx, by, bt = b[0], b[1], b[2]
    out = np.empty((n, 3))
    for i in range(n):
        c, s = cos_a[i], sin_a[i]
        out[i, 0] = a[i, 0] + c * bx - s * by
        out[i, 1] = a[i, 1] + s * bx + c * by
        out[i, 2] = wrap_angle(a[i, 2] + bt)
    return out

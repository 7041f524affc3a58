"""Optional numba kernel for `deskew.deskew_beams`: the endpoints' three planar moves in one pass.

numpy's version makes some 20 passes over the (B,) beams of every update (~50 us at 240 beams, issue 22). Here the
sines and cosines stay numpy's (the caller passes them, so their bits are numpy's on every machine) and the rest
are deskew_beams' float64 operations in its order, without fma (numba contracts nothing by default): the same
bytes as the reference (tests/test_laser2d_deskew.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def deskewed_xy(ranges, cos_b, sin_b, mx, my, cos_m, sin_m, mount, cos_l, sin_l, back, cos_k, sin_k):
    """(B,) x and (B,) y of each beam's endpoint in the laser frame at the scan's stamp.

    ranges, cos_b, sin_b (B,): the beams and their bearings' cosines and sines; mx, my, cos_m, sin_m (B,): the base's
    motion at each beam's time and its heading's cosine and sine; mount (3,) the laser in the base, cos_l, sin_l of
    its yaw; back (3,) its inverse, cos_k, sin_k of that yaw."""
    n = ranges.shape[0]
    x = np.empty(n)
    y = np.empty(n)
    for i in range(n):
        px = ranges[i] * cos_b[i]
        py = ranges[i] * sin_b[i]
        bx = mount[0] + cos_l * px - sin_l * py
        by = mount[1] + sin_l * px + cos_l * py
        ex = mx[i] + cos_m[i] * bx - sin_m[i] * by
        ey = my[i] + sin_m[i] * bx + cos_m[i] * by
        x[i] = back[0] + cos_k * ex - sin_k * ey
        y[i] = back[1] + sin_k * ex + cos_k * ey
    return x, y

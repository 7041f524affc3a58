"""Optional numba kernels for the beams of every laser2d update: `scan.select_beams` and `deskew.deskew_beams`.

numpy's versions make some 12 passes over the scan's ranges and 20 over the chosen beams (~30 and ~50 us a scan at
720 / 240 beams, issue 22). Here the selection is its comparisons and integer arithmetic in one pass (the same
indices), and the deskewing keeps numpy's sines and cosines (the caller passes them, so their bits are numpy's on
every machine) with deskew_beams' float64 operations in its order, without fma (numba contracts nothing by
default): the same bytes as the references (tests/test_laser2d_pipeline_numba.py).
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


@njit(cache=True)
def valid_beams(ranges, range_min, range_max, keep_max_range, wanted):
    """(chosen indices (C,) int64, valid count) of `select_beams`: the returns in [range_min, range_max) (with
    `keep_max_range` also those >= range_max and +inf, read as range_max; never NaN), then `wanted` of them spread
    evenly, first and last kept (`evenly_spaced`; wanted >= 2)."""
    n = ranges.shape[0]
    valid = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        r = np.float64(ranges[i])
        if (np.isfinite(r) and r >= range_min and r < range_max) or (keep_max_range and r >= range_max):
            valid[count] = i
            count += 1
    if count <= wanted:
        return valid[:count].copy(), count
    chosen = np.empty(wanted, dtype=np.int64)
    for k in range(wanted):
        chosen[k] = valid[(k * (count - 1)) // (wanted - 1)]
    return chosen, count

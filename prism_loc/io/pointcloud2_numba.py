"""An optional numba kernel for `pointcloud2.decode_pointcloud2`: x, y, z of little-endian float32 fields in one pass.

numpy copies the three fields out of the strided structured view, tests finiteness and zero point by point in six
array passes, and gathers the kept points column by column: ~0.35 ms for a 16 x 900 sweep under load, at every
cloud (issue 22). Here each point's three floats are read from the blob's float32 view, tested and copied once; the
same points (in order), the same float32 values, the same counts of dropped points. Used only when every offset,
`point_step` and `row_step` are multiples of 4 bytes and the fields are '<f4' on a little-endian machine
(`pointcloud2.use_numba(False)` forces numpy, the reference; tests/test_pointcloud2_layouts.py checks both).
numba is imported when this module is: import it lazily.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def xyz_kept(words, height, width, row_words, point_words, ox, oy, oz):
    """(xyz (M, 3) float32, kept (M,) int64 point indices row-major, zero points, non-finite points) of the
    height x width points of `words` (the blob as float32) at word offsets ox, oy, oz within each point."""
    n = height * width
    xyz = np.empty((n, 3), np.float32)
    kept = np.empty(n, np.int64)
    m = 0
    zero = nonfinite = 0
    for r in range(height):
        for c in range(width):
            base = r * row_words + c * point_words
            x, y, z = words[base + ox], words[base + oy], words[base + oz]
            if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
                nonfinite += 1
            elif x == 0.0 and y == 0.0 and z == 0.0:
                zero += 1
            else:
                xyz[m, 0], xyz[m, 1], xyz[m, 2] = x, y, z
                kept[m] = r * width + c
                m += 1
    return xyz[:m].copy(), kept[:m].copy(), zero, nonfinite

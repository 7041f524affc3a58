"""An optional numba kernel for `batch_score.score_poses`: the same arithmetic fused into one loop per point.

numpy reaches about 80-130 ms of CPU for 500 poses x 2000 points (one voxel each) on the project's machine,
over ndt3d's 50 ms budget: each of its ~25 passes streams 10^6-element temporaries through memory. Fused, each
point is transformed, hashed, gathered and scored in registers, and the poses are spread over the cores with
`prange` (each pose's sum stays serial, so results do not depend on the thread count).

numba is optional and imported only when this module is: `batch_score` falls back to numpy without it. The numpy
path is the reference; tests/test_ndt_score.py checks that the two agree. The arithmetic mirrors
`batch_score._block_scores` and `voxel_hash.VoxelHash.lookup` step by step, but for the exponential.

The exponential was 10 of the kernel's 26 ms at 500 poses x 2000 points (libm's `exp`, one call a pair, which LLVM
cannot vectorise). Each pose's exponents are now gathered into a buffer and `exp_nonpositive` evaluates them in a
loop LLVM vectorises (Cody-Waite reduction by ln 2, a degree-13 Taylor polynomial by Estrin's scheme, the power
of two added to the exponent bits): within 2 ulp of libm's exp (1 ulp on 40 % of arguments, exact on 60 %), 3x
faster; arguments below -708 (results below 2^-1021, a subnormal or zero) give 0. A deliberate numeric change:
the scores move in their last bits (tests/test_ndt_score.py: 1e-11 relative to numpy, 2 ulp to `math.exp`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from prism_loc.ndt.hash_numba import hash_find

# exp(x) = 2^k exp(r), k = round(x / ln 2), r = x - k ln 2 in [-ln 2 / 2, ln 2 / 2] (Cody & Waite 1980: ln 2 in
# two parts, fdlibm's, so k ln2_hi is exact for |k| < 2^20); exp(r) by its Taylor series to r^13 (truncation
# < 2^-60 relative at |r| = ln 2 / 2).
_LOG2E = 1.4426950408889634  # 1 / ln 2
_LN2_HI = 6.93147180369123816490e-01  # fdlibm's ln2_hi, the leading 32 bits of ln 2
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - ln2_hi
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + _ROUND) - _ROUND is y rounded to the nearest integer (|y| < 2^51)
_EXP_FLOOR = -708.0  # below it exp(x) < 2^-1021: the power of two would leave the normal range
_C0, _C1, _C2, _C3 = 1.0, 1.0, 1.0 / 2, 1.0 / 6
_C4, _C5, _C6, _C7 = 1.0 / 24, 1.0 / 120, 1.0 / 720, 1.0 / 5040
_C8, _C9, _C10, _C11 = 1.0 / 40320, 1.0 / 362880, 1.0 / 3628800, 1.0 / 39916800
_C12, _C13 = 1.0 / 479001600, 1.0 / 6227020800


@njit(cache=True, fastmath=False)
def exp_nonpositive(a, out, exponent_bits, n):
    """out[:n] = exp(a[:n]) for a <= 0 (small positive round-off too), 0 where a < -708; within 2 ulp of libm.

    Three loops that LLVM vectorises: the polynomial (Estrin's scheme: a short dependency chain), then 2^k added
    to its exponent bits as an integer (the polynomial lies in [0.7, 1.42], so the sum stays a normal double for
    k >= -1021), then the floor. exponent_bits: an int64 scratch buffer of at least n.
    """
    for i in range(n):
        x = max(a[i], _EXP_FLOOR)
        k = (x * _LOG2E + _ROUND) - _ROUND
        r = (x - k * _LN2_HI) - k * _LN2_LO
        r2 = r * r
        r4 = r2 * r2
        p03 = (_C0 + _C1 * r) + (_C2 + _C3 * r) * r2
        p47 = (_C4 + _C5 * r) + (_C6 + _C7 * r) * r2
        p811 = (_C8 + _C9 * r) + (_C10 + _C11 * r) * r2
        p07 = p03 + p47 * r4
        p813 = p811 + (_C12 + _C13 * r) * r4
        out[i] = p07 + p813 * (r4 * r4)
        exponent_bits[i] = np.int64(k) << 52
    bits = out.view(np.int64)
    for i in range(n):
        bits[i] += exponent_bits[i]
    for i in range(n):
        if a[i] < _EXP_FLOOR:
            out[i] = 0.0


@njit(cache=True, parallel=True, fastmath=False)
def pose_scores(points, rot, trans, res, offset, clamp_lo, clamp_hi, bits, deltas, hash_keys, hash_values,
                size_bits, max_probe, table, d2):  # fmt: skip
    """(P,) sums of exp(-d2 / 2 q) over each pose's (point, voxel) pairs; see batch_score._block_scores.

    The poses go to `prange` in blocks, each with its own buffers of exponents; each pose's pairs are summed
    serially in point order, so neither the blocks nor the thread count change a bit.
    """
    n_poses, n_points, n_nb = rot.shape[0], points.shape[0], deltas.shape[0]
    none = table.shape[0] - 1  # the table's "no voxel" row
    out = np.zeros(n_poses)
    n_blocks = min(n_poses, 64)
    for b in prange(n_blocks):
        exponents = np.empty(n_points * n_nb)
        values = np.empty(n_points * n_nb)
        scratch = np.empty(n_points * n_nb, dtype=np.int64)
        for j in range(b * n_poses // n_blocks, (b + 1) * n_poses // n_blocks):
            r = rot[j] / res
            t = trans[j] / res + offset
            n = 0
            for m in range(n_points):
                px, py, pz = points[m, 0], points[m, 1], points[m, 2]
                ux = r[0, 0] * px + r[0, 1] * py + r[0, 2] * pz + t[0]
                uy = r[1, 0] * px + r[1, 1] * py + r[1, 2] * pz + t[1]
                uz = r[2, 0] * px + r[2, 1] * py + r[2, 2] * pz + t[2]
                ix = np.int64(min(max(ux, clamp_lo), clamp_hi))
                iy = np.int64(min(max(uy, clamp_lo), clamp_hi))
                iz = np.int64(min(max(uz, clamp_lo), clamp_hi))
                base = (ix << (2 * bits)) | (iy << bits) | iz
                for k in range(n_nb):
                    row = hash_find(base + deltas[k], hash_keys, hash_values, size_bits, max_probe, none)
                    if row == none:
                        continue
                    dx = ux - table[row, 0]
                    dy = uy - table[row, 1]
                    dz = uz - table[row, 2]
                    q = dx * (table[row, 3] * dx + table[row, 4] * dy + table[row, 5] * dz)
                    q += dy * (table[row, 6] * dy + table[row, 7] * dz) + table[row, 8] * dz * dz
                    exponents[n] = -0.5 * d2 * q
                    n += 1
            exp_nonpositive(exponents, values, scratch, n)
            total = 0.0
            for i in range(n):
                total += values[i]
            out[j] = total
    return out

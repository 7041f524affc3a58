"""An optional numba kernel for `batch_score.score_poses`: the same arithmetic fused into one loop per point.

numpy reaches about 80-130 ms of CPU for 500 poses x 2000 points (one voxel each) on the project's machine,
over ndt3d's 50 ms budget: each of its ~25 passes streams 10^6-element temporaries through memory. Fused, each
point is transformed, looked up, gathered and scored without temporaries.

The kernel runs `LANES` poses side by side (issue 22: 17.9 -> 8.3 ms of CPU at 500 poses x 2000 points, one
thread). For each point, the loops over the lanes transform it by the lanes' poses, clamp and truncate to a cell
of the map's dense index (`dense_index.DenseIndex`, or the hash of `voxel_hash` for a map too large for one),
evaluate the exponential and add to the lanes' sums: LLVM vectorises those loops across the lanes (AVX2: 4
doubles an instruction), and the lanes' sums are independent chains where one pose's 2000 serial additions were
one chain of dependent adds. The grid loads, the table gather and the quadratic form stay scalar. A pose's sum
still runs over its (point, voxel) pairs in point order, and a lane without a voxel adds exactly 0.0, so every
pose's score is the same double as the earlier kernel's (one pose at a time, hash lookups, the exponentials
compacted per pose), for any number of poses and lanes. One thread: the poses are not spread with `prange`
(numba's workers spin between short parallel regions on this shared 2-core machine: score_numba's docstring
measures it; benchmarks/README.md "ndt3d" this kernel's threaded variant, no better).

The exponential: Cody-Waite reduction by ln 2, a degree-13 Taylor polynomial by Estrin's scheme, the power of
two added to the exponent bits (`exp_nonpositive`): within 2 ulp of libm's exp (1 ulp on 40 % of arguments,
exact on 60 %), in loops LLVM vectorises, where libm's `exp` is one call a pair; arguments below -708 (results
below 2^-1021, a subnormal or zero) give 0. A deliberate numeric change against numpy (c85be4f): the scores move
in their last bits (tests/test_ndt_score.py: 1e-11 relative to numpy, 2 ulp to `math.exp`).

numba is optional and imported only when this module is: `batch_score` falls back to numpy without it. The numpy
path is the reference; tests/test_ndt_score.py checks that the two agree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.ndt.hash_numba import hash_find

# exp(x) = 2^k exp(r), k = round(x / ln 2), r = x - k ln 2 in [-ln 2 / 2, ln 2 / 2] (Cody & Waite 1980: ln 2 in
# two parts, fdlibm's, so k ln2_hi is exact for |k| < 2^20); exp(r) by its Taylor series to r^13 (truncation
# < 2^-60 relative at |r| = ln 2 / 2).
_LOG2E = 1.4426950408889634  # 1 / ln 2
_LN2_HI = 6.93147180369123816490e-01  # fdlibm's ln2_hi, the leading 32 bits of ln 2
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - ln2_hi
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + _ROUND) - _ROUND is y rounded to the nearest integer (|y| < 2^51)
_ROUND_BITS = np.float64(_ROUND).view(np.int64).item()  # k + _ROUND's bits are _ROUND's plus k, for |k| < 2^51
_EXP_FLOOR = -708.0  # below it exp(x) < 2^-1021: the power of two would leave the normal range
_NO_VOXEL = -1.0e3  # an exponent below the floor: the exponential of a lane without a voxel is exactly 0
LANES = 32  # poses scored side by side: 8 AVX2 registers a loop; 16 ran at 1.05x its time, 8 and 4 at 1.9x
_C0, _C1, _C2, _C3 = 1.0, 1.0, 1.0 / 2, 1.0 / 6
_C4, _C5, _C6, _C7 = 1.0 / 24, 1.0 / 120, 1.0 / 720, 1.0 / 5040
_C8, _C9, _C10, _C11 = 1.0 / 40320, 1.0 / 362880, 1.0 / 3628800, 1.0 / 39916800
_C12, _C13 = 1.0 / 479001600, 1.0 / 6227020800


@njit(cache=True, fastmath=False, inline="always")
def exp_nonpositive(a, out, rounded, n):
    """out[:n] = exp(a[:n]) for a <= 0 (small positive round-off too), 0 where a < -708; within 2 ulp of libm.

    Two loops that LLVM vectorises: the polynomial (Estrin's scheme: a short dependency chain), then 2^k added
    to its exponent bits as an integer (the polynomial lies in [0.7, 1.42], so the sum stays a normal double for
    k >= -1021) with the floor. k comes from the bits of the rounded k + _ROUND, not from a double -> int64
    conversion (none in AVX2: LLVM would leave the loop scalar). rounded: a float64 scratch buffer of >= n.
    """
    for i in range(n):
        x = max(a[i], _EXP_FLOOR)
        kr = x * _LOG2E + _ROUND
        k = kr - _ROUND
        r = (x - k * _LN2_HI) - k * _LN2_LO
        r2 = r * r
        r4 = r2 * r2
        p03 = (_C0 + _C1 * r) + (_C2 + _C3 * r) * r2
        p47 = (_C4 + _C5 * r) + (_C6 + _C7 * r) * r2
        p811 = (_C8 + _C9 * r) + (_C10 + _C11 * r) * r2
        p07 = p03 + p47 * r4
        p813 = p811 + (_C12 + _C13 * r) * r4
        out[i] = p07 + p813 * (r4 * r4)
        rounded[i] = kr
    bits, k_bits = out.view(np.int64), rounded.view(np.int64)
    for i in range(n):
        bits[i] = bits[i] + ((k_bits[i] - _ROUND_BITS) << 52) if a[i] >= _EXP_FLOOR else 0


@njit(cache=True, fastmath=False)
def lane_scores(points, rot, trans, res, offset, d2, table, use_dense, cells, origin, shape, low, high, cell_deltas,
                clamp_lo, clamp_hi, bits, key_deltas, hash_keys, hash_values, size_bits, max_probe):  # fmt: skip
    """(P,) sums of exp(-d2 / 2 q) over each pose's (point, voxel) pairs; see batch_score._block_scores.

    Lookups by the dense index when `use_dense` (cells, origin (3,) int64, shape (3,), low / high (3,) clamp,
    cell_deltas (K,) int32 of the neighbour offsets), else by the hash (clamp_lo / clamp_hi, key bits, key_deltas
    (K,) int64, the table of `VoxelHash`). table: `batch_score._map_table`, its last row standing for no voxel.
    """
    n_poses, n_points, n_nb = rot.shape[0], points.shape[0], key_deltas.shape[0]
    none = table.shape[0] - 1
    out = np.zeros(n_poses)
    pose = np.empty((12, LANES))  # R / res row by row, then t / res + offset, per lane
    ux, uy, uz = np.empty(LANES), np.empty(LANES), np.empty(LANES)
    cell = np.empty(LANES, dtype=np.int32)
    key = np.empty(LANES, dtype=np.int64)
    rows = np.empty(LANES, dtype=np.int64)
    exponents, values, rounded, sums = np.empty(LANES), np.empty(LANES), np.empty(LANES), np.empty(LANES)
    lox, loy, loz, hix, hiy, hiz = low[0], low[1], low[2], high[0], high[1], high[2]
    # the cell's flat position in doubles (exact: integers below 2^24), which AVX2 converts to int32 4 at a time
    ox, oy, oz = float(origin[0]), float(origin[1]), float(origin[2])
    syz, sz = float(shape[1] * shape[2]), float(shape[2])
    for start in range(0, n_poses, LANES):
        for lane in range(LANES):
            j = min(start + lane, n_poses - 1)  # the last block's spare lanes repeat the last pose
            r = rot[j] / res
            t = trans[j] / res + offset
            for a in range(3):
                pose[3 * a, lane], pose[3 * a + 1, lane], pose[3 * a + 2, lane] = r[a, 0], r[a, 1], r[a, 2]
                pose[9 + a, lane] = t[a]
            sums[lane] = 0.0
        for m in range(n_points):
            px, py, pz = points[m, 0], points[m, 1], points[m, 2]
            for lane in range(LANES):
                ux[lane] = pose[0, lane] * px + pose[1, lane] * py + pose[2, lane] * pz + pose[9, lane]
                uy[lane] = pose[3, lane] * px + pose[4, lane] * py + pose[5, lane] * pz + pose[10, lane]
                uz[lane] = pose[6, lane] * px + pose[7, lane] * py + pose[8, lane] * pz + pose[11, lane]
            if use_dense:
                for lane in range(LANES):
                    cx = np.floor(min(max(ux[lane], lox), hix)) - ox
                    cy = np.floor(min(max(uy[lane], loy), hiy)) - oy
                    cz = np.floor(min(max(uz[lane], loz), hiz)) - oz
                    cell[lane] = np.int32((cx * syz + cy * sz) + cz)
            else:
                for lane in range(LANES):
                    ix = np.int64(min(max(ux[lane], clamp_lo), clamp_hi))
                    iy = np.int64(min(max(uy[lane], clamp_lo), clamp_hi))
                    iz = np.int64(min(max(uz[lane], clamp_lo), clamp_hi))
                    key[lane] = (ix << (2 * bits)) | (iy << bits) | iz
            for k in range(n_nb):
                if use_dense:
                    dk = cell_deltas[k]
                    for lane in range(LANES):
                        rows[lane] = cells[cell[lane] + dk]
                else:
                    for lane in range(LANES):
                        rows[lane] = hash_find(key[lane] + key_deltas[k], hash_keys, hash_values, size_bits,
                                               max_probe, none)  # fmt: skip
                for lane in range(LANES):
                    row = rows[lane]
                    dx = ux[lane] - table[row, 0]
                    dy = uy[lane] - table[row, 1]
                    dz = uz[lane] - table[row, 2]
                    q = dx * (table[row, 3] * dx + table[row, 4] * dy + table[row, 5] * dz)
                    q += dy * (table[row, 6] * dy + table[row, 7] * dz) + table[row, 8] * dz * dz
                    exponents[lane] = -0.5 * d2 * q if row != none else _NO_VOXEL
                exp_nonpositive(exponents, values, rounded, LANES)
                for lane in range(LANES):
                    sums[lane] += values[lane]
        for lane in range(min(LANES, n_poses - start)):
            out[start + lane] = sums[lane]
    return out

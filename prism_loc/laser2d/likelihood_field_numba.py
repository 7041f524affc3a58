"""Optional numba kernels for the likelihood-field models: endpoint transform, table gather and sum, fused.

numpy spends about 10 passes over N x B temporaries per update (complex multiply-add, two clips, two casts, the
index, the gather, the row sum; benchmarks/README.md "Where the time goes"). Here each endpoint is transformed,
looked up and summed without temporaries, on one thread (`endpoint_sums`; the beam-skipping counts spread the
beams over the cores with `prange`). Each particle's sum over its beams stays serial, in beam order, so the result
depends neither on the thread count nor on its neighbours: the same inputs give the same bytes on every run.

The arithmetic mirrors `GridIndexer.flat_indices` step by step, in float32, so every endpoint lands in the same
cell as in numpy. numpy's complex64 multiply is itself machine dependent: its AVX2 / AVX-512 loops compute the
real part as fma(a.re, b.re, -(a.im * b.im)) and the imaginary part as fma(a.re, b.im, a.im * b.re), its plain
loop rounds each product. `fused` picks which one to mirror (likelihood_field probes numpy once), the fused form
with LLVM's fma; rounded product by product instead, ~2 endpoints in 10^6 fell into the neighbouring cell. The
laser pose in cell units repeats geometry.compose's float64 operations, bit for bit. Only the order of the float64
sum over beams differs from numpy's pairwise sum, hence agreement to ~1e-12 relative, not bit for bit;
tests/test_laser2d_numba.py checks it.

numba is optional and imported only when this module is, on the first sensor update (`likelihood_field`
falls back to numpy without it). The numpy path is the reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from prism_loc.mcl.kld_numba import wrap_angle


@intrinsic
def _fma32(typingctx, a, b, c):
    """float32 a * b + c rounded once (LLVM's fma; numba offers no fma of its own)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@njit(cache=True, inline="always")
def _endpoint(px, py, c, s, bx, by, fused):
    """float32 (px + i py) + (c + i s)(bx + i by), rounded as numpy's complex64 multiply, then add."""
    if fused:
        ex = _fma32(c, bx, -(s * by)) + px
        ey = _fma32(c, by, s * bx) + py
    else:
        ex = (c * bx - s * by) + px
        ey = (c * by + s * bx) + py
    return ex, ey


@njit(cache=True, inline="always")
def _cell(ex, ey, row_max, col_max, stride):
    """Flat padded-cell index of an endpoint in cell units: clip onto the border, truncate (np.clip, astype).

    int32 as GridIndexer.flat_indices has it (so a padded map must stay below 2^31 cells either way): LLVM turns
    the min / max and the float32 -> int32 truncation into 8-wide AVX2 instructions, where int64 has no vector
    conversion, which made the transform pass two thirds of the kernel (issue 22).
    """
    zero = np.float32(0.0)
    ey = min(max(ey, zero), row_max)
    ex = min(max(ex, zero), col_max)
    return np.int32(ey) * stride + np.int32(ex)


@njit(cache=True, inline="always")
def _cell_pose(pose, frame):
    """float32 (x, y, cos, sin) of a map-frame pose (3,) in padded-cell units, as GridIndexer.flat_indices has them.

    frame = (x, y, cos, sin, yaw) of GridIndexer's grid_from_map and 1 / resolution. The same float64 operations
    in the same order as geometry.compose and wrap_angle (kld_numba.wrap_angle, bit for bit), then
    numpy's exp(1j yaw) = (cos yaw, sin yaw) from the C library, then one rounding to float32.
    """
    ox, oy, oc, os, oyaw, inv_res = frame[0], frame[1], frame[2], frame[3], frame[4], frame[5]
    x = ox + oc * pose[0] - os * pose[1]
    y = oy + os * pose[0] + oc * pose[1]
    yaw = wrap_angle(oyaw + pose[2])
    px = np.float32(x * inv_res + 1.0)
    py = np.float32(y * inv_res + 1.0)
    return px, py, np.float32(np.cos(yaw)), np.float32(np.sin(yaw))


@njit(cache=True, parallel=True, fastmath=False)
def cell_poses(poses, frame):
    """(x, y, cos, sin) (N,) float32 arrays of `_cell_pose` for map-frame poses (N, 3)."""
    n = poses.shape[0]
    px, py = np.empty(n, np.float32), np.empty(n, np.float32)
    c, s = np.empty(n, np.float32), np.empty(n, np.float32)
    for j in prange(n):
        px[j], py[j], c[j], s[j] = _cell_pose(poses[j], frame)
    return px, py, c, s


LANES = 4  # particles summed side by side in endpoint_sums


@njit(cache=True, inline="always")
def _cells(poses, j, frame, beam_x, beam_y, row_max, col_max, stride, fused, cells):
    """cells[:] = the flat cells of the endpoints of every beam seen from pose j (a loop LLVM vectorises)."""
    px, py, c, s = _cell_pose(poses[j], frame)
    for k in range(beam_x.shape[0]):
        ex, ey = _endpoint(px, py, c, s, beam_x[k], beam_y[k], fused)
        cells[k] = _cell(ex, ey, row_max, col_max, stride)


@njit(cache=True, fastmath=False)
def endpoint_sums(poses, frame, beam_x, beam_y, table, height, width, fused):  # fmt: skip
    """(N,) float64 sum over beams of `table` (flat, padded by one cell) at the endpoints of each pose.

    poses (N, 3) float64 laser poses in the map frame, frame as in `_cell_pose`; beam_x, beam_y (B,) float32: the
    endpoints in the laser frame, in cells. An endpoint off the map is clipped onto the border, which holds the
    off-map value (GridIndexer).

    Two passes per group of LANES particles: the transform into cells (SIMD), then the gather and sum, LANES
    particles side by side, each with its own float64 sum over its beams in beam order: LANES independent
    addition chains for the CPU to overlap (one chain waits ~4 cycles an add), and each particle's sum the same
    bits as if it were alone. One thread: on this 2-core machine shared with other work, the parallel version
    cost 8 % more CPU for no wall time (benchmarks/README.md, issue 22); 2.9x less CPU than the version before.
    """
    n, b = poses.shape[0], beam_x.shape[0]
    stride = np.int32(width + 2)
    row_max = np.float32(height + 1)
    col_max = np.float32(width + 1)
    out = np.empty(n)
    cells = np.empty((LANES, b), dtype=np.int32)
    whole = n - n % LANES
    for j in range(0, whole, LANES):
        for lane in range(LANES):
            _cells(poses, j + lane, frame, beam_x, beam_y, row_max, col_max, stride, fused, cells[lane])
        t0 = t1 = t2 = t3 = 0.0
        for k in range(b):
            t0 += np.float64(table[cells[0, k]])
            t1 += np.float64(table[cells[1, k]])
            t2 += np.float64(table[cells[2, k]])
            t3 += np.float64(table[cells[3, k]])
        out[j], out[j + 1], out[j + 2], out[j + 3] = t0, t1, t2, t3
    for j in range(whole, n):
        _cells(poses, j, frame, beam_x, beam_y, row_max, col_max, stride, fused, cells[0])
        total = 0.0
        for k in range(b):
            total += np.float64(table[cells[0, k]])
        out[j] = total
    return out


@njit(cache=True, parallel=True, fastmath=False)
def endpoint_counts(pos_x, pos_y, head_c, head_s, beam_x, beam_y, flags, height, width, fused):  # fmt: skip
    """(B,) int64 per beam: how many poses put its endpoint on a cell where `flags` (flat, padded, bool) is set.

    Integer sums, so exact in any order; `prange` runs over the beams.
    """
    n, b = pos_x.shape[0], beam_x.shape[0]
    stride = np.int32(width + 2)
    row_max = np.float32(height + 1)
    col_max = np.float32(width + 1)
    out = np.zeros(b, dtype=np.int64)
    for k in prange(b):
        bx, by = beam_x[k], beam_y[k]
        count = 0
        for j in range(n):
            ex, ey = _endpoint(pos_x[j], pos_y[j], head_c[j], head_s[j], bx, by, fused)
            if flags[_cell(ex, ey, row_max, col_max, stride)]:
                count += 1
        out[k] = count
    return out

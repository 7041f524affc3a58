"""Optional numba kernels for the likelihood-field models: endpoint transform, table gather and sum, fused.

numpy spends about 10 passes over N x B temporaries per update (complex multiply-add, two clips, two casts, the
index, the gather, the row sum; benchmarks/README.md "Where the time goes"). Here each endpoint is transformed,
looked up and summed without temporaries, and the particles are spread over the cores with `prange`. Each
particle's sum over its beams stays serial, in beam order, so the result does not depend on the thread count or on the
scheduling: the same inputs give the same bytes on every run.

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
    """Flat padded-cell index of an endpoint in cell units: clip onto the border, truncate (np.clip, astype)."""
    zero = np.float32(0.0)
    ey = zero if ey < zero else (row_max if ey > row_max else ey)
    ex = zero if ex < zero else (col_max if ex > col_max else ex)
    return np.int64(ey) * stride + np.int64(ex)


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


@njit(cache=True, parallel=True, fastmath=False)
def endpoint_sums(poses, frame, beam_x, beam_y, table, height, width, fused):  # fmt: skip
    """(N,) float64 sum over beams of `table` (flat, padded by one cell) at the endpoints of each pose.

    poses (N, 3) float64 laser poses in the map frame, frame as in `_cell_pose`; beam_x, beam_y (B,) float32: the
    endpoints in the laser frame, in cells. An endpoint off the map is clipped onto the border, which holds the
    off-map value (GridIndexer).
    """
    n, b = poses.shape[0], beam_x.shape[0]
    stride = width + 2
    row_max = np.float32(height + 1)
    col_max = np.float32(width + 1)
    out = np.empty(n)
    chunks = min(n, 64)  # one index buffer per chunk of particles; each particle's result is independent of it
    for chunk in prange(chunks):
        cells = np.empty(b, dtype=np.int64)
        for j in range(chunk * n // chunks, (chunk + 1) * n // chunks):
            px, py, c, s = _cell_pose(poses[j], frame)
            # Two passes per particle: the transform vectorises (SIMD) when the gather's serial sum is kept out.
            for k in range(b):
                ex, ey = _endpoint(px, py, c, s, beam_x[k], beam_y[k], fused)
                cells[k] = _cell(ex, ey, row_max, col_max, stride)
            total = 0.0
            for k in range(b):
                total += np.float64(table[cells[k]])
            out[j] = total
    return out


@njit(cache=True, parallel=True, fastmath=False)
def endpoint_counts(pos_x, pos_y, head_c, head_s, beam_x, beam_y, flags, height, width, fused):  # fmt: skip
    """(B,) int64 per beam: how many poses put its endpoint on a cell where `flags` (flat, padded, bool) is set.

    Integer sums, so exact in any order; `prange` runs over the beams.
    """
    n, b = pos_x.shape[0], beam_x.shape[0]
    stride = width + 2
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

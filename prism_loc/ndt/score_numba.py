"""An optional numba kernel for `score.score_derivatives`: score, gradient and Hessian of one pose in one fused loop.

NDT registration evaluates the score and its derivatives 1-3 times per Newton iteration for 10^4-10^5 points.
numpy's `score_derivatives` streams about 30 temporaries of (pairs, 3, 3) through memory per call (12 ms for
10,000 points on the project's machine); fused, each point is transformed, hashed (`voxel_hash.VoxelHash`, as
`batch_numba` does), and its (voxel) pairs scored and differentiated in registers.

The points are split into a fixed number of chunks (`CHUNKS`) summed in chunk order. The chunks run one after the
other on the calling thread, not in `prange` threads: one evaluation is 0.3-5 ms of work, and numba's OpenMP
workers spin-wait between such short parallel regions. On the project's shared 2-core machine (load average 7-12)
the threaded kernel cost 15x the CPU of this one in fusion3d's replay (172 ms against 12 ms of CPU a registration
of ~1,200 points) and 2.6x its wall time on the 15,950-point pair of benchmarks/register.py (826 ms against 318
ms); the chunks keep the summation order of that threaded version, so its results are unchanged to the bit
(issue 22). The arithmetic mirrors `score.score_derivatives`
term by term (Magnusson 2009 eqs. 6.12, 6.13); tests/test_ndt_registration.py checks that they agree.
numba is imported when this module is: import it lazily (`registration` does).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.ndt.hash_numba import hash_find
from prism_loc.ndt.radius_score import DELTAS_27, OFFSETS_27, RADIUS_NEIGHBOURS
from prism_loc.ndt.voxel_hash import VoxelHash
from prism_loc.ndt.voxel_map import KEY_BITS, KEY_FIELD_OFFSET, MAX_INDEX, NEIGHBOUR_OFFSETS, NdtVoxelMap, key_deltas

CHUNKS = 16  # partial sums per call; fixed so the summation order is the same on any number of cores
_LANES = 1 + 6 + 36  # value, gradient, Hessian (row-major; upper triangle filled, mirrored afterwards)


class FusedScore:
    """The map's tables laid out for the kernel; `__call__` matches `score_derivatives(...)` for one pose."""

    def __init__(self, ndt_map: NdtVoxelMap, neighbours: int = 1) -> None:
        self.resolution = ndt_map.resolution
        if neighbours == RADIUS_NEIGHBOURS:  # PCL's radius search, radius = resolution (radius_score)
            offsets, deltas, self.radius2 = OFFSETS_27, DELTAS_27, ndt_map.resolution**2
        else:
            offsets, deltas, self.radius2 = NEIGHBOUR_OFFSETS[neighbours], key_deltas(neighbours), np.inf
        # For every voxel a point can fall in, the map voxels among its neighbours, as one list (CSR): a point
        # costs one hash lookup, not one per neighbour (27 lookups were 3/4 of the radius mode's time). Voxel
        # v at offset o is a neighbour of the query voxel v - o; entries sorted by query, then by offset.
        n_voxels, n_offsets = len(ndt_map), len(deltas)
        query = (ndt_map.keys[:, None] - deltas[None, :]).ravel()
        offset_index = np.tile(np.arange(n_offsets), n_voxels)
        order = np.lexsort((offset_index, query))
        keys, starts = np.unique(query[order], return_index=True)
        index = VoxelHash(keys)
        self.hash_keys, self.hash_values = index.table_keys, index.table_values
        self.size_bits, self.max_probe, self.missing = index.size_bits, index.max_probe, index.missing
        self.starts = np.r_[starts, len(order)].astype(np.int64)
        self.voxels = np.repeat(np.arange(n_voxels, dtype=np.int64), n_offsets)[order]
        self.offsets = np.ascontiguousarray(offsets[offset_index[order]])
        self.means = np.ascontiguousarray(ndt_map.means, dtype=np.float64)
        self.icovs = np.ascontiguousarray(ndt_map.inverse_covariances, dtype=np.float64)
        self.clamp = (float(KEY_FIELD_OFFSET - MAX_INDEX - 2), float(KEY_FIELD_OFFSET + MAX_INDEX + 2))

    def __call__(
        self,
        points: np.ndarray,
        rot: np.ndarray,
        trans: np.ndarray,
        d_rot: np.ndarray,
        d2_rot: np.ndarray,
        d1: float,
        d2: float,
        order: int,
    ) -> tuple[float, np.ndarray, np.ndarray, int]:
        """(value, gradient (6,), Hessian (6, 6), pairs) of contiguous float64 points (M, 3) at R, t with the
        rotation's derivatives dR (3, 3, 3) and d2R (3, 3, 3, 3) from `euler.rotation_derivatives`."""
        sums, pairs = derivative_sums(points, rot, trans, d_rot, d2_rot, self.resolution, float(KEY_FIELD_OFFSET),
                                      self.clamp[0], self.clamp[1], KEY_BITS, self.hash_keys, self.hash_values,
                                      self.size_bits, self.max_probe, self.missing, self.starts, self.voxels,
                                      self.offsets, self.means, self.icovs, d1, d2, order, CHUNKS,
                                      self.radius2)  # fmt: skip
        value, gradient, hessian, n_pairs = chunk_totals(sums, pairs)
        return value, gradient, hessian, n_pairs


@njit(cache=True, fastmath=False)
def chunk_totals(sums, pairs):
    """(value, gradient (6,), Hessian (6, 6), pairs) from the chunks' sums, as numpy's `sums.sum(axis=0)` (row by
    row, in chunk order) and `np.triu(h) + np.triu(h, 1).T` (each entry plus 0.0) give them, to the bit; compiled,
    as these few numpy calls cost as much as scoring a small scan."""
    total = sums[0].copy()
    for c in range(1, sums.shape[0]):
        for k in range(sums.shape[1]):
            total[k] += sums[c, k]
    hessian = np.empty((6, 6))
    for i in range(6):
        for j in range(i, 6):
            hessian[i, j] = hessian[j, i] = total[7 + 6 * i + j] + 0.0
    count = 0
    for c in range(pairs.shape[0]):
        count += pairs[c]
    return total[0], total[1:7].copy(), hessian, count


@njit(cache=True, fastmath=False)
def derivative_sums(points, rot, trans, d_rot, d2_rot, res, offset, clamp_lo, clamp_hi, bits, hash_keys, hash_values,
                    size_bits, max_probe, missing, starts, voxels, offsets, means, icovs, d1, d2, order, n_chunks,
                    radius2):  # fmt: skip
    """(n_chunks, 43) partial sums (value, gradient, Hessian upper triangle) and (n_chunks,) pair counts.

    Written out in scalars (h{i}{j}: Hessian entry i, j; a{i}: x'^T Sigma^-1 dx'/dp_i; j{a}{k}: the point's
    Jacobian, eq. 6.19; t{a}{k}: Sigma^-1 times it) so every accumulator stays in a register.
    """
    n_points = points.shape[0]
    use_radius = radius2 < np.inf
    out = np.zeros((n_chunks, 43))
    pairs = np.zeros(n_chunks, dtype=np.int64)
    for c in range(n_chunks):
        # the rotation's derivatives as scalars (r{k}{a}{b} = dR / d theta_k [a, b]; q{i}{j}{a}{b} = d2R / d theta_i d theta_j)
        r000, r001, r002 = d_rot[0, 0, 0], d_rot[0, 0, 1], d_rot[0, 0, 2]
        r010, r011, r012 = d_rot[0, 1, 0], d_rot[0, 1, 1], d_rot[0, 1, 2]
        r020, r021, r022 = d_rot[0, 2, 0], d_rot[0, 2, 1], d_rot[0, 2, 2]
        r100, r101, r102 = d_rot[1, 0, 0], d_rot[1, 0, 1], d_rot[1, 0, 2]
        r110, r111, r112 = d_rot[1, 1, 0], d_rot[1, 1, 1], d_rot[1, 1, 2]
        r120, r121, r122 = d_rot[1, 2, 0], d_rot[1, 2, 1], d_rot[1, 2, 2]
        r200, r201, r202 = d_rot[2, 0, 0], d_rot[2, 0, 1], d_rot[2, 0, 2]
        r210, r211, r212 = d_rot[2, 1, 0], d_rot[2, 1, 1], d_rot[2, 1, 2]
        r220, r221, r222 = d_rot[2, 2, 0], d_rot[2, 2, 1], d_rot[2, 2, 2]
        q0000, q0001, q0002 = d2_rot[0, 0, 0, 0], d2_rot[0, 0, 0, 1], d2_rot[0, 0, 0, 2]
        q0010, q0011, q0012 = d2_rot[0, 0, 1, 0], d2_rot[0, 0, 1, 1], d2_rot[0, 0, 1, 2]
        q0020, q0021, q0022 = d2_rot[0, 0, 2, 0], d2_rot[0, 0, 2, 1], d2_rot[0, 0, 2, 2]
        q0100, q0101, q0102 = d2_rot[0, 1, 0, 0], d2_rot[0, 1, 0, 1], d2_rot[0, 1, 0, 2]
        q0110, q0111, q0112 = d2_rot[0, 1, 1, 0], d2_rot[0, 1, 1, 1], d2_rot[0, 1, 1, 2]
        q0120, q0121, q0122 = d2_rot[0, 1, 2, 0], d2_rot[0, 1, 2, 1], d2_rot[0, 1, 2, 2]
        q0200, q0201, q0202 = d2_rot[0, 2, 0, 0], d2_rot[0, 2, 0, 1], d2_rot[0, 2, 0, 2]
        q0210, q0211, q0212 = d2_rot[0, 2, 1, 0], d2_rot[0, 2, 1, 1], d2_rot[0, 2, 1, 2]
        q0220, q0221, q0222 = d2_rot[0, 2, 2, 0], d2_rot[0, 2, 2, 1], d2_rot[0, 2, 2, 2]
        q1100, q1101, q1102 = d2_rot[1, 1, 0, 0], d2_rot[1, 1, 0, 1], d2_rot[1, 1, 0, 2]
        q1110, q1111, q1112 = d2_rot[1, 1, 1, 0], d2_rot[1, 1, 1, 1], d2_rot[1, 1, 1, 2]
        q1120, q1121, q1122 = d2_rot[1, 1, 2, 0], d2_rot[1, 1, 2, 1], d2_rot[1, 1, 2, 2]
        q1200, q1201, q1202 = d2_rot[1, 2, 0, 0], d2_rot[1, 2, 0, 1], d2_rot[1, 2, 0, 2]
        q1210, q1211, q1212 = d2_rot[1, 2, 1, 0], d2_rot[1, 2, 1, 1], d2_rot[1, 2, 1, 2]
        q1220, q1221, q1222 = d2_rot[1, 2, 2, 0], d2_rot[1, 2, 2, 1], d2_rot[1, 2, 2, 2]
        q2200, q2201, q2202 = d2_rot[2, 2, 0, 0], d2_rot[2, 2, 0, 1], d2_rot[2, 2, 0, 2]
        q2210, q2211, q2212 = d2_rot[2, 2, 1, 0], d2_rot[2, 2, 1, 1], d2_rot[2, 2, 1, 2]
        q2220, q2221, q2222 = d2_rot[2, 2, 2, 0], d2_rot[2, 2, 2, 1], d2_rot[2, 2, 2, 2]
        value = 0.0
        g0 = g1 = g2 = g3 = g4 = g5 = 0.0
        h00 = h01 = h02 = h03 = h04 = h05 = h11 = h12 = h13 = h14 = h15 = 0.0
        h22 = h23 = h24 = h25 = h33 = h34 = h35 = h44 = h45 = h55 = 0.0
        count = 0
        for m in range(c * n_points // n_chunks, (c + 1) * n_points // n_chunks):
            px, py, pz = points[m, 0], points[m, 1], points[m, 2]
            xx = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
            xy = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
            xz = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
            ux = min(max(xx / res + offset, clamp_lo), clamp_hi)
            uy = min(max(xy / res + offset, clamp_lo), clamp_hi)
            uz = min(max(xz / res + offset, clamp_lo), clamp_hi)
            ix, iy, iz = np.int64(ux), np.int64(uy), np.int64(uz)
            # squared distances (m^2) to the voxel's lower and upper faces along each axis
            fx, fy, fz = (ux - ix) * res, (uy - iy) * res, (uz - iz) * res
            lx, ly, lz = fx * fx, fy * fy, fz * fz
            hx, hy, hz = (res - fx) ** 2, (res - fy) ** 2, (res - fz) ** 2
            have_jacobian = False
            j00 = j01 = j02 = j10 = j11 = j12 = j20 = j21 = j22 = 0.0
            wb0 = 0.0
            wb1 = 0.0
            wb2 = 0.0
            key = (ix << (2 * bits)) | (iy << bits) | iz
            query = hash_find(key, hash_keys, hash_values, size_bits, max_probe, missing)
            if query == missing:  # no map voxel among the neighbours
                continue
            for k in range(starts[query], starts[query + 1]):
                row = voxels[k]
                if use_radius:
                    # a neighbour whose nearest face / edge / corner is beyond the radius cannot hold a mean within it
                    ox, oy, oz = offsets[k, 0], offsets[k, 1], offsets[k, 2]
                    gap = (lx if ox < 0 else (hx if ox > 0 else 0.0)) + (ly if oy < 0 else (hy if oy > 0 else 0.0))
                    gap += lz if oz < 0 else (hz if oz > 0 else 0.0)
                    if gap > radius2:
                        continue
                dx = xx - means[row, 0]
                dy = xy - means[row, 1]
                dz = xz - means[row, 2]
                if use_radius and dx * dx + dy * dy + dz * dz > radius2:  # PCL's radius search: means within it
                    continue
                count += 1
                s00, s01, s02 = icovs[row, 0, 0], icovs[row, 0, 1], icovs[row, 0, 2]
                s11, s12, s22 = icovs[row, 1, 1], icovs[row, 1, 2], icovs[row, 2, 2]
                b0 = s00 * dx + s01 * dy + s02 * dz
                b1 = s01 * dx + s11 * dy + s12 * dz
                b2 = s02 * dx + s12 * dy + s22 * dz
                e = np.exp(-0.5 * d2 * (dx * b0 + dy * b1 + dz * b2))
                value -= d1 * e  # eqs. 6.9, 6.10
                if order < 1:
                    continue
                if not have_jacobian:  # ja: j{a}{k} = (dR / d theta_k p)_a, eq. 6.19
                    j00 = r000 * px + r001 * py + r002 * pz
                    j01 = r100 * px + r101 * py + r102 * pz
                    j02 = r200 * px + r201 * py + r202 * pz
                    j10 = r010 * px + r011 * py + r012 * pz
                    j11 = r110 * px + r111 * py + r112 * pz
                    j12 = r210 * px + r211 * py + r212 * pz
                    j20 = r020 * px + r021 * py + r022 * pz
                    j21 = r120 * px + r121 * py + r122 * pz
                    j22 = r220 * px + r221 * py + r222 * pz
                    have_jacobian = True
                wt = d1 * d2 * e
                a0, a1, a2 = b0, b1, b2
                a3 = b0 * j00 + b1 * j10 + b2 * j20
                a4 = b0 * j01 + b1 * j11 + b2 * j21
                a5 = b0 * j02 + b1 * j12 + b2 * j22
                g0 += wt * a0
                g1 += wt * a1
                g2 += wt * a2
                g3 += wt * a3
                g4 += wt * a4
                g5 += wt * a5
                if order < 2:
                    continue
                # eq. 6.13: -d2 a_i a_j + dx'/dp_i^T S dx'/dp_j (+ the second-derivative term below)
                t00 = s00 * j00 + s01 * j10 + s02 * j20
                t01 = s00 * j01 + s01 * j11 + s02 * j21
                t02 = s00 * j02 + s01 * j12 + s02 * j22
                t10 = s01 * j00 + s11 * j10 + s12 * j20
                t11 = s01 * j01 + s11 * j11 + s12 * j21
                t12 = s01 * j02 + s11 * j12 + s12 * j22
                t20 = s02 * j00 + s12 * j10 + s22 * j20
                t21 = s02 * j01 + s12 * j11 + s22 * j21
                t22 = s02 * j02 + s12 * j12 + s22 * j22
                c2 = -d2 * wt
                h00 += c2 * a0 * a0 + wt * s00
                h01 += c2 * a0 * a1 + wt * s01
                h02 += c2 * a0 * a2 + wt * s02
                h03 += c2 * a0 * a3 + wt * t00
                h04 += c2 * a0 * a4 + wt * t01
                h05 += c2 * a0 * a5 + wt * t02
                h11 += c2 * a1 * a1 + wt * s11
                h12 += c2 * a1 * a2 + wt * s12
                h13 += c2 * a1 * a3 + wt * t10
                h14 += c2 * a1 * a4 + wt * t11
                h15 += c2 * a1 * a5 + wt * t12
                h22 += c2 * a2 * a2 + wt * s22
                h23 += c2 * a2 * a3 + wt * t20
                h24 += c2 * a2 * a4 + wt * t21
                h25 += c2 * a2 * a5 + wt * t22
                h33 += c2 * a3 * a3 + wt * (j00 * t00 + j10 * t10 + j20 * t20)
                h34 += c2 * a3 * a4 + wt * (j00 * t01 + j10 * t11 + j20 * t21)
                h35 += c2 * a3 * a5 + wt * (j00 * t02 + j10 * t12 + j20 * t22)
                h44 += c2 * a4 * a4 + wt * (j01 * t01 + j11 * t11 + j21 * t21)
                h45 += c2 * a4 * a5 + wt * (j01 * t02 + j11 * t12 + j21 * t22)
                h55 += c2 * a5 * a5 + wt * (j02 * t02 + j12 * t12 + j22 * t22)
                wb0 += wt * b0
                wb1 += wt * b1
                wb2 += wt * b2
            if order >= 2 and have_jacobian:
                # eqs. 6.20, 6.21: x' S d2x'/dtheta_i dtheta_j, summed over the point's voxels first
                h33 += (
                    wb0 * (q0000 * px + q0001 * py + q0002 * pz)
                    + wb1 * (q0010 * px + q0011 * py + q0012 * pz)
                    + wb2 * (q0020 * px + q0021 * py + q0022 * pz)
                )
                h34 += (
                    wb0 * (q0100 * px + q0101 * py + q0102 * pz)
                    + wb1 * (q0110 * px + q0111 * py + q0112 * pz)
                    + wb2 * (q0120 * px + q0121 * py + q0122 * pz)
                )
                h35 += (
                    wb0 * (q0200 * px + q0201 * py + q0202 * pz)
                    + wb1 * (q0210 * px + q0211 * py + q0212 * pz)
                    + wb2 * (q0220 * px + q0221 * py + q0222 * pz)
                )
                h44 += (
                    wb0 * (q1100 * px + q1101 * py + q1102 * pz)
                    + wb1 * (q1110 * px + q1111 * py + q1112 * pz)
                    + wb2 * (q1120 * px + q1121 * py + q1122 * pz)
                )
                h45 += (
                    wb0 * (q1200 * px + q1201 * py + q1202 * pz)
                    + wb1 * (q1210 * px + q1211 * py + q1212 * pz)
                    + wb2 * (q1220 * px + q1221 * py + q1222 * pz)
                )
                h55 += (
                    wb0 * (q2200 * px + q2201 * py + q2202 * pz)
                    + wb1 * (q2210 * px + q2211 * py + q2212 * pz)
                    + wb2 * (q2220 * px + q2221 * py + q2222 * pz)
                )
        out[c, 0] = value
        out[c, 1] = g0
        out[c, 2] = g1
        out[c, 3] = g2
        out[c, 4] = g3
        out[c, 5] = g4
        out[c, 6] = g5
        out[c, 7] = h00
        out[c, 8] = h01
        out[c, 9] = h02
        out[c, 10] = h03
        out[c, 11] = h04
        out[c, 12] = h05
        out[c, 14] = h11
        out[c, 15] = h12
        out[c, 16] = h13
        out[c, 17] = h14
        out[c, 18] = h15
        out[c, 21] = h22
        out[c, 22] = h23
        out[c, 23] = h24
        out[c, 24] = h25
        out[c, 28] = h33
        out[c, 29] = h34
        out[c, 30] = h35
        out[c, 35] = h44
        out[c, 36] = h45
        out[c, 42] = h55
        pairs[c] = count
    return out, pairs

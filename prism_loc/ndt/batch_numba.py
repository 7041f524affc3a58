"""An optional numba kernel for `batch_score.score_poses`: the same arithmetic fused into one loop per point.

numpy reaches about 80-130 ms of CPU for 500 poses x 2000 points (one voxel each) on the project's machine,
over ndt3d's 50 ms budget: each of its ~25 passes streams 10^6-element temporaries through memory. Fused, each
point is transformed, hashed, gathered and scored in registers, and the poses are spread over the cores with
`prange` (each pose's sum stays serial, so results do not depend on the thread count).

numba is optional and imported only when this module is: `batch_score` falls back to numpy without it. The numpy
path is the reference; tests/test_ndt_score.py checks that the two agree. The arithmetic mirrors
`batch_score._block_scores` and `voxel_hash.VoxelHash.lookup` step by step.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True, parallel=True, fastmath=False)
def pose_scores(points, rot, trans, res, offset, clamp_lo, clamp_hi, bits, deltas, hash_keys, hash_values,
                size_bits, max_probe, table, d2):  # fmt: skip
    """(P,) sums of exp(-d2 / 2 q) over each pose's (point, voxel) pairs; see batch_score._block_scores."""
    n_poses, n_points, n_nb = rot.shape[0], points.shape[0], deltas.shape[0]
    mask = np.int64((1 << size_bits) - 1)
    shift = np.uint64(64 - size_bits)
    out = np.zeros(n_poses)
    for j in prange(n_poses):
        r = rot[j] / res
        t = trans[j] / res + offset
        total = 0.0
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
                key = base + deltas[k]
                slot = np.int64((np.uint64(key) * _GOLDEN) >> shift)
                row = table.shape[0] - 1  # "no voxel"
                for probe in range(max_probe + 1):
                    s = (slot + probe) & mask
                    found = hash_keys[s]
                    if found == key:
                        row = hash_values[s]
                        break
                    if found == -1:
                        break
                if row == table.shape[0] - 1:
                    continue
                dx = ux - table[row, 0]
                dy = uy - table[row, 1]
                dz = uz - table[row, 2]
                q = dx * (table[row, 3] * dx + table[row, 4] * dy + table[row, 5] * dz)
                q += dy * (table[row, 6] * dy + table[row, 7] * dz) + table[row, 8] * dz * dz
                total += np.exp(-0.5 * d2 * q)
        out[j] = total
    return out

"""Optional numba kernel for KLD sampling: the occupied-bin count of every prefix of the candidates, by hashing.

numpy finds the first occurrence of each bin key with `np.unique(return_index=True)`, a stable sort: about 1.2 ms
of the ~3 ms of resampling 20000 particles (benchmarks/README.md). One pass over the keys with an open-addressing
hash (Fibonacci hashing, linear probing, load <= 1/2) is linear and does nav2's sample-by-sample bookkeeping
(pf_update_resample inserting each sample into its kd-tree) in the same order. The counts are integers, so this
path and numpy's give the same numbers exactly; `kld.occupied_bins` uses it when numba is installed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def occupied_bins(keys):
    """(M,) int64: how many distinct keys keys[: i + 1] holds, for every i."""
    m = keys.shape[0]
    slots, used, mask, shift = key_set(m)
    out = np.empty(m, dtype=np.int64)
    occupied = 0
    for i in range(m):
        occupied += add_key(keys[i], slots, used, mask, shift)
        out[i] = occupied
    return out


@njit(cache=True, inline="always")
def key_set(m):
    """An empty open-addressing set for up to m int64 keys (load <= 1/2): slots, used flags, mask, shift."""
    size_bits = 4
    while (1 << size_bits) < 2 * m:
        size_bits += 1
    mask = np.uint64((1 << size_bits) - 1)
    shift = np.uint64(64 - size_bits)
    return np.empty(1 << size_bits, dtype=np.int64), np.zeros(1 << size_bits, dtype=np.bool_), mask, shift


@njit(cache=True, inline="always")
def add_key(key, slots, used, mask, shift):
    """Insert key into a `key_set`; 1 if it was new, else 0 (Fibonacci hashing, linear probing)."""
    slot = (np.uint64(key) * _GOLDEN) >> shift
    while used[slot] and slots[slot] != key:
        slot = (slot + np.uint64(1)) & mask
    if used[slot]:
        return 0
    used[slot] = True
    slots[slot] = key
    return 1


@njit(cache=True, inline="always")
def wrap_angle(angle):
    """geometry.wrap_angle's (angle + pi) % 2 pi - pi, bit for bit; numba's float % is Python's, as numpy's."""
    two_pi = 2.0 * np.pi
    shifted = angle + np.pi
    # fmod(a, 2 pi) is a itself for 0 < a < 2 pi (exact), so the common case skips the libm call.
    wrapped = shifted if 0.0 < shifted < two_pi else shifted % two_pi
    return wrapped - np.pi


@njit(cache=True, error_model="numpy")
def bin_coordinates(poses, size_xy, size_yaw, yaw_bins):
    """(N, 3) int64 bins of poses (N, 3): kld.bin_coordinates' float64 operations in its order, one pass."""
    n = poses.shape[0]
    out = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = pose_bin(poses, i, size_xy, size_yaw, yaw_bins)
    return out


@njit(cache=True, inline="always", error_model="numpy")
def pose_bin(poses, i, size_xy, size_yaw, yaw_bins):
    """The bin (x, y, yaw) of poses[i], yaw clipped to 0 .. yaw_bins - 1."""
    kx = np.int64(np.floor(poses[i, 0] / size_xy))
    ky = np.int64(np.floor(poses[i, 1] / size_xy))
    kt = np.int64(np.floor((wrap_angle(poses[i, 2]) + np.pi) / size_yaw))
    return kx, ky, min(max(kt, 0), yaw_bins - 1)

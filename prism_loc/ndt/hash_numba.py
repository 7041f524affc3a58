"""`voxel_hash.VoxelHash.lookup` of one key inside a numba kernel (batch_numba, score_numba): Fibonacci hashing,
linear probing; numba is imported when this module is."""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # voxel_hash._GOLDEN


@njit(cache=True, inline="always")
def hash_find(key, hash_keys, hash_values, size_bits, max_probe, missing):
    """The value stored for int64 `key` in the table (hash_keys, hash_values of 2^size_bits slots), or `missing`."""
    mask = np.int64((1 << size_bits) - 1)
    slot = np.int64((np.uint64(key) * _GOLDEN) >> np.uint64(64 - size_bits))
    for probe in range(max_probe + 1):
        s = (slot + probe) & mask
        found = hash_keys[s]
        if found == key:
            return hash_values[s]
        if found == -1:  # voxel_hash._EMPTY
            return missing
    return missing

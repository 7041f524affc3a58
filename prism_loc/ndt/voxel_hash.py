"""An open-addressing hash of voxel keys for lookups in O(1): the batched score's replacement for searchsorted.

`np.searchsorted` into V sorted keys costs about log2(V) dependent cache misses per query (65 ms for 10^6
queries into 20,000 voxels on the project's machine), most of NDT-MCL's update. Here a key goes to slot
(key * 0x9E3779B97F4A7C15 mod 2^64) >> (64 - b) of a table of 2^b >= 4 V slots (Fibonacci hashing, Knuth TAOCP
vol. 3 sec. 6.4), with linear probing on collisions. At a load of 1/4 nearly every query is answered by its first
slot (a hit, or an empty slot: a miss), so a lookup is one multiply, one shift and one gather per query; the few
queries that meet another key go on to the next slot, in rounds over the shrinking remainder (at most
`max_probe` + 1 rounds, known from the build). Both build and lookup are vectorised: no loop over keys.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # 2^64 / golden ratio, odd
_EMPTY = -1  # packed voxel keys are > 0 (every field is offset to be positive)


class VoxelHash:
    """Maps int64 keys > 0 to their position 0..V-1 in `keys`; missing keys map to `missing` (V by default)."""

    def __init__(self, keys: np.ndarray, load: float = 0.25) -> None:
        keys = np.asarray(keys, dtype=np.int64)
        if keys.size and keys.min() <= 0:
            raise ValueError("voxel keys must be > 0")
        self.size_bits = max(4, int(np.ceil(np.log2(max(len(keys), 1) / load))))
        size = 1 << self.size_bits
        self._mask = np.int64(size - 1)
        self.table_keys = np.full(size, _EMPTY, dtype=np.int64)
        self.table_values = np.full(size, len(keys), dtype=np.int64)
        self.missing = len(keys)
        home = self._home(keys)
        pending = np.arange(len(keys))
        probe = 0
        while pending.size:
            slot = (home[pending] + probe) & self._mask
            free = self.table_keys[slot] == _EMPTY
            cand, cand_slot = pending[free], slot[free]
            # of the keys that reach one free slot in the same round, the first takes it; the rest probe on
            taken_slot, first = np.unique(cand_slot, return_index=True)
            self.table_keys[taken_slot] = keys[cand[first]]
            self.table_values[taken_slot] = cand[first]
            placed = np.zeros(len(pending), dtype=bool)
            placed[np.flatnonzero(free)[first]] = True
            pending = pending[~placed]
            probe += 1
        self.max_probe = max(probe - 1, 0)

    def _home(self, keys: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):
            return ((keys.astype(np.uint64) * _GOLDEN) >> np.uint64(64 - self.size_bits)).astype(np.int64)

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Positions (same shape as keys) of int64 keys; `missing` for keys not in the table."""
        keys = np.asarray(keys, dtype=np.int64)
        shape = keys.shape
        keys = keys.ravel()
        slot = self._home(keys)
        found = self.table_keys[slot]
        out = self.table_values[slot]
        # a key not in its home slot: a miss if the slot is empty, else probe on (rare at load 1/4)
        rest = np.flatnonzero((found != keys) & (found != _EMPTY))
        out[rest] = self.missing
        for probe in range(1, self.max_probe + 1):
            if rest.size == 0:
                break
            s = (slot[rest] + probe) & self._mask
            f = self.table_keys[s]
            hit = f == keys[rest]
            out[rest[hit]] = self.table_values[s[hit]]
            rest = rest[~hit & (f != _EMPTY)]
        return out.reshape(shape)

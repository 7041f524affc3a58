"""Optional numba kernel for the estimate's clustering: connected components of occupied KLD bins.

The numpy reference (`clustering.bin_cluster_labels_numpy`) finds the bins with `np.unique`, their 13 forward
neighbours with 13 `searchsorted` passes and the components with scipy's `connected_components` on a sparse
graph: about 2 ms an update at 500-2000 particles, almost all of it call overhead (scipy validates and converts
the graph every time), twice the filter's own update on the office log (benchmarks/README.md, "replay").

Here one pass does it: hash the keys (as kld_numba does), merge each bin with its neighbours that are occupied
(union-find), then number the components as scipy's traversal does, in the order of their first bin in key order
(scipy labels the component of node 0 first, then that of the lowest unlabelled node, ...). The labels are integers, so they equal
the reference's exactly (tests/test_mcl_clustering.py); `clustering.bin_cluster_labels` uses this when numba is
installed.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True, inline="always")
def _slot(slots, used, key, mask, shift):
    """Open-addressing slot of `key` (Fibonacci hashing, linear probing): its own, or the empty one to take."""
    slot = (np.uint64(key) * _GOLDEN) >> shift
    while used[slot] and slots[slot] != key:
        slot = (slot + np.uint64(1)) & mask
    return slot


@njit(cache=True)
def bin_cluster_labels(bins, offsets, offset, span, yaw_bins):
    """((N,) int64 component label of each particle's bin, component count) for bins (N, 3) int64.

    `offsets` (13, 3) the forward neighbour offsets, `offset`, `span`, `yaw_bins` kld.encode_bins' constants.
    """
    n = bins.shape[0]
    size_bits = 4
    while (1 << size_bits) < 2 * n:  # load <= 1/2
        size_bits += 1
    mask = np.uint64((1 << size_bits) - 1)
    shift = np.uint64(64 - size_bits)
    slots = np.empty(1 << size_bits, dtype=np.int64)
    slot_bin = np.empty(1 << size_bits, dtype=np.int64)
    used = np.zeros(1 << size_bits, dtype=np.bool_)
    unique_keys = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)  # a particle of each bin, bins in order of first appearance
    bin_of = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(n):
        key = ((bins[i, 0] + offset) * span + (bins[i, 1] + offset)) * yaw_bins + bins[i, 2]
        slot = _slot(slots, used, key, mask, shift)
        if not used[slot]:
            used[slot], slots[slot], slot_bin[slot] = True, key, k
            unique_keys[k], first[k] = key, i
            k += 1
        bin_of[i] = slot_bin[slot]
    # Union-find over the bins' ranks in key order, the smaller rank the root: a component's root is its first
    # bin in key order.
    rank = np.empty(k, dtype=np.int64)
    rank[np.argsort(unique_keys[:k])] = np.arange(k)
    parent = np.arange(k)
    for u in range(k):
        bx, by, bt = bins[first[u], 0], bins[first[u], 1], bins[first[u], 2]
        for o in range(offsets.shape[0]):
            nt = (bt + offsets[o, 2]) % yaw_bins  # yaw wraps around
            key = ((bx + offsets[o, 0] + offset) * span + (by + offsets[o, 1] + offset)) * yaw_bins + nt
            slot = _slot(slots, used, key, mask, shift)
            if used[slot]:
                a, b = _root(parent, rank[u]), _root(parent, rank[slot_bin[slot]])
                if a != b:
                    parent[max(a, b)] = min(a, b)
    labels = np.empty(k, dtype=np.int64)
    count = 0
    for r in range(k):  # components numbered by their first bin in key order, as scipy's traversal does
        root = _root(parent, r)
        if root == r:
            labels[r] = count
            count += 1
        else:
            labels[r] = labels[root]
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        out[i] = labels[rank[bin_of[i]]]
    return out, count


@njit(cache=True)
def weighted_sums(labels, count, weights, x, y, cos_yaw, sin_yaw):
    """(8, K) per-cluster sums of w, w x, w y, w cos, w sin, w x^2, w y^2, w x y, over the particles in order.

    np.bincount(labels, values) adds in particle order, as this loop does, and the products are formed as the
    reference forms them (w * x**2 is w * (x * x), w * x * y is (w * x) * y): the same floats, bit for bit.
    """
    out = np.zeros((8, count))
    for i in range(labels.shape[0]):
        c, w, xi, yi = labels[i], weights[i], x[i], y[i]
        out[0, c] += w
        out[1, c] += w * xi
        out[2, c] += w * yi
        out[3, c] += w * cos_yaw[i]
        out[4, c] += w * sin_yaw[i]
        out[5, c] += w * (xi * xi)
        out[6, c] += w * (yi * yi)
        out[7, c] += w * xi * yi
    return out

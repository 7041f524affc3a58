"""Optional numba kernels for `resample.kld_resample`: the low-variance draws gathered in shuffled order, the
KLD prefix (bins, keys, occupied-bin counts and the stop) in one pass that stops where KLD sampling stops, and the
convergence check that follows every resampling (`filter.converged`).

numpy spends some 40 calls on a resampling (~0.2-0.4 ms with 2000 candidates, issue 22); most of it is call
overhead and the binning of candidates past the KLD stop, which nav2 never draws (pf_update_resample). Both kernels
do numpy's float64 operations in numpy's order (a sequential cumsum, one division per element, the searchsorted
of sorted pointers as a merge), so their results are the reference's bit for bit; the random draws stay numpy
Generator calls in `resample.py`, in the same order. tests/test_mcl_resample.py checks the two paths agree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.mcl.kld_numba import add_key, key_set, pose_bin


@njit(cache=True, error_model="numpy")
def low_variance_gather(particles, weights, offset, order):
    """(len(order), 3) particles[low_variance(weights, offset)[order]]: `resample.low_variance_resample` with the
    draw `offset` in [0, 1), weights >= 0 (so the cumulative sum is sorted and a merge is numpy's searchsorted)."""
    n = weights.shape[0]
    count = order.shape[0]
    cumulative = np.empty(n)
    total = 0.0
    for j in range(n):
        total += weights[j]
        cumulative[j] = total
    last = cumulative[n - 1]
    for j in range(n):
        cumulative[j] = cumulative[j] / last
    drawn = np.empty(count, dtype=np.int64)
    j = 0
    for i in range(count):
        pointer = (offset + float(i)) / count
        while j < n and cumulative[j] <= pointer:  # searchsorted(side="right"): the first entry > pointer
            j += 1
        drawn[i] = min(j, n - 1)
    out = np.empty((count, 3))
    for i in range(count):
        src = drawn[order[i]]
        out[i, 0] = particles[src, 0]
        out[i, 1] = particles[src, 1]
        out[i, 2] = particles[src, 2]
    return out


@njit(cache=True, error_model="numpy")
def kld_prefix(poses, size_xy, size_yaw, yaw_bins, key_offset, key_span, limits):
    """(n, bins (n, 3)): how many candidates (in draw order) KLD sampling keeps and their bins; `limits[k - 1]` is
    the sample limit with k occupied bins. kld.bin_coordinates, encode_bins, occupied_bins and kld_sample_count in
    one pass, stopping at the first candidate i with i + 1 > limit(bins among the first i + 1)."""
    m = poses.shape[0]
    bins = np.empty((m, 3), dtype=np.int64)
    slots, used, mask, shift = key_set(m)
    occupied = 0
    for i in range(m):
        kx, ky, kt = pose_bin(poses, i, size_xy, size_yaw, yaw_bins)
        bins[i, 0], bins[i, 1], bins[i, 2] = kx, ky, kt
        occupied += add_key(
            ((kx + key_offset) * key_span + (ky + key_offset)) * yaw_bins + kt, slots, used, mask, shift
        )
        if i + 1 > limits[occupied - 1]:
            return i + 1, bins[: i + 1]
    return m, bins


@njit(cache=True)
def converged(particles, distance):
    """filter.converged for C-contiguous (N, 3) particles: numpy's mean over axis 0 of such an array adds the rows
    in order (no pairwise sum across rows), so the sequential sums divided by N are its bits."""
    n = particles.shape[0]
    sx = 0.0
    sy = 0.0
    for i in range(n):
        sx += particles[i, 0]
        sy += particles[i, 1]
    mx = sx / n
    my = sy / n
    for i in range(n):
        if not (abs(particles[i, 0] - mx) <= distance and abs(particles[i, 1] - my) <= distance):
            return False
    return True

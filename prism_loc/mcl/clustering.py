"""The pose estimate: clusters of occupied KLD bins and the statistics of the heaviest one.

nav2 labels the connected components of occupied histogram bins, each bin touching its 26 neighbours
(nav2_amcl/src/pf/pf_kdtree.c, pf_kdtree_cluster), then sums weight, mean and covariance per cluster
(pf.c, pf_cluster_stats); amcl_node publishes the mean of the heaviest cluster (getMaxWeightHyp). beluga does the
same in beluga/algorithm/cluster_based_estimation.hpp. Two differences, both fixes:
- yaw bins wrap around (nav2 bins the unwrapped yaw, so one heading near +-pi can split into two clusters);
- the circular yaw variance -2 ln R uses the mean resultant length R of the cluster's normalised weights
  (nav2 forgets to divide by the cluster weight, inflating the variance of any cluster lighter than 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from prism_loc.mcl import kld
from prism_loc.mcl.kld import YAW_BINS, bin_coordinates, encode_bins

# The 13 "forward" neighbour offsets of the 26-neighbourhood; the graph is undirected, so half suffice.
_OFFSETS = np.array(
    [(dx, dy, dt) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dt in (-1, 0, 1) if (dx, dy, dt) > (0, 0, 0)],
    dtype=np.int64,
)


@dataclass
class Clusters:
    """Per-cluster statistics, heaviest first."""

    weights: np.ndarray  # (K,) sum of normalised particle weights
    means: np.ndarray  # (K, 3) x, y, circular-mean yaw
    covariances: np.ndarray  # (K, 3, 3); yaw decoupled, as in nav2
    labels: np.ndarray  # (N,) cluster of each particle, in the heaviest-first order

    @property
    def count(self) -> int:
        return len(self.weights)


def bin_cluster_labels(bins: np.ndarray) -> tuple[np.ndarray, int]:
    """(N,) connected-component label of each particle's bin (26-neighbourhood, wrapped yaw), and the count:
    with numba by union-find (`clustering_numba`: 0.09 ms against 4.7 ms at 2000 particles), else the numpy reference; the
    same integers."""
    kernels = _kernels()
    if kernels is not None and len(bins) > 0:
        bins = np.ascontiguousarray(bins, dtype=np.int64)
        labels, count = kernels.bin_cluster_labels(bins, _OFFSETS, kld._OFFSET, kld._SPAN, YAW_BINS)
        return labels, int(count)
    return bin_cluster_labels_numpy(bins)


def bin_cluster_labels_numpy(bins: np.ndarray) -> tuple[np.ndarray, int]:
    """The numpy + scipy reference of `bin_cluster_labels`: bins by `np.unique`, components by scipy."""
    keys = encode_bins(bins)
    unique_keys, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    unique_bins = bins[first]
    k = len(unique_keys)
    rows, cols = [np.arange(k)], [np.arange(k)]
    for offset in _OFFSETS:
        neighbour = unique_bins + offset
        neighbour[:, 2] %= YAW_BINS
        nkeys = encode_bins(neighbour)
        pos = np.minimum(np.searchsorted(unique_keys, nkeys), k - 1)
        found = unique_keys[pos] == nkeys
        rows.append(np.flatnonzero(found))
        cols.append(pos[found])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(k, k))
    count, bin_labels = connected_components(graph, directed=False)
    return bin_labels[inverse], int(count)


def _weighted_sums(labels: np.ndarray, count: int, poses: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(8, K) per-cluster sums of w, w x, w y, w cos yaw, w sin yaw, w x^2, w y^2, w x y (one numba pass when
    numba is installed, else eight np.bincount; the same floats)."""
    x, y = np.ascontiguousarray(poses[:, 0]), np.ascontiguousarray(poses[:, 1])
    cos_yaw, sin_yaw = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    kernels = _kernels()
    if kernels is not None and len(labels) > 0:
        w = np.ascontiguousarray(weights, dtype=np.float64)
        return kernels.weighted_sums(labels, count, w, x, y, cos_yaw, sin_yaw)
    values = (weights, weights * x, weights * y, weights * cos_yaw, weights * sin_yaw)
    values += (weights * x**2, weights * y**2, weights * x * y)
    return np.stack([np.bincount(labels, v, minlength=count) for v in values])


@lru_cache(maxsize=1)
def _kernels():
    """The clustering_numba module, or None without numba (imported at the first estimate)."""
    try:
        from prism_loc.mcl import clustering_numba
    except ImportError:
        return None
    return clustering_numba


def cluster_particles(poses: np.ndarray, weights: np.ndarray, bins: np.ndarray | None = None) -> Clusters:
    """Cluster statistics of a weighted particle set (weights sum to 1); `bins` if already known.

    The per-cluster arithmetic runs on the rows of the (8, K) sums at once: the same elementwise operations as one
    array per statistic (the same bits), in a third of the numpy calls (issue 22: every update, K mostly 1)."""
    labels, count = bin_cluster_labels(bin_coordinates(poses) if bins is None else bins)
    sums = _weighted_sums(labels, count, poses, weights)
    if count == 1:
        return _one_cluster(sums[:, 0].tolist(), labels)
    return _clusters(sums, count, labels)


def _clusters(sums: np.ndarray, count: int, labels: np.ndarray) -> Clusters:
    """The statistics of `count` clusters from their (8, count) `_weighted_sums` and the particles' labels."""
    w = sums[0]
    # mx, my, mean cos, mean sin, then E[x^2], E[y^2], E[x y] of each cluster
    ratios = sums[1:] / np.where(w > 0.0, w, 1.0)
    # Heaviest first; ties keep the lower label (stable sort), so the order is deterministic.
    order = np.argsort(-w, kind="stable")
    if count > 1:
        ratios = ratios[:, order]
    mx, my, mc, ms = ratios[:4]
    resultant = np.minimum(np.maximum(np.hypot(mc, ms), 1e-300), 1.0)  # np.clip's result, without its wrapper
    cov = np.zeros((count, 3, 3))
    # cxx = E[x^2] - mx^2, cyy = E[y^2] - my^2 (x**2 is x * x in numpy), cxy = E[x y] - mx my
    cov[:, 0, 0], cov[:, 1, 1] = np.maximum(ratios[4:6] - ratios[0:2] * ratios[0:2], 0.0)
    cov[:, 0, 1] = cov[:, 1, 0] = ratios[6] - mx * my
    cov[:, 2, 2] = -2.0 * np.log(resultant)
    means = np.empty((count, 3))
    means[:, 0], means[:, 1], means[:, 2] = mx, my, np.arctan2(ms, mc)
    if count == 1:  # the one cluster is label 0 already
        return Clusters(weights=w[order], means=means, covariances=cov, labels=labels)
    rank = np.empty(count, dtype=np.int64)
    rank[order] = np.arange(count)
    return Clusters(weights=w[order], means=means, covariances=cov, labels=rank[labels])


def _one_cluster(sums: list[float], labels: np.ndarray) -> Clusters:
    """`cluster_particles` of one cluster (most updates) from its 8 sums, on Python floats: the array version's
    operations on each number (IEEE arithmetic rounds the same; max and min keep a NaN as np.maximum and np.minimum
    do), numpy's own hypot, log and arctan2 on the scalars (their ufunc loops, as on a one-element array)."""
    w, sx, sy, sc, ss, sxx, syy, sxy = sums
    safe = w if w > 0.0 else 1.0
    mx, my, mc, ms = sx / safe, sy / safe, sc / safe, ss / safe
    resultant = min(max(np.hypot(mc, ms), 1e-300), 1.0)
    cov = np.zeros((1, 3, 3))
    cov[0, 0, 0] = max(sxx / safe - mx * mx, 0.0)
    cov[0, 1, 1] = max(syy / safe - my * my, 0.0)
    cov[0, 0, 1] = cov[0, 1, 0] = sxy / safe - mx * my
    cov[0, 2, 2] = -2.0 * np.log(resultant)
    means = np.array([[mx, my, np.arctan2(ms, mc)]])
    return Clusters(weights=np.array([w]), means=means, covariances=cov, labels=labels)

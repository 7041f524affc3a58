"""KLD-adaptive sample counts (Fox 2003, "Adapting the sample size in particle filters through KLD-sampling").

Particles fall into histogram bins of 0.5 m x 0.5 m x 10 deg (nav2_amcl/src/pf/pf.c, pf_kdtree_alloc sizes). With
k occupied bins, n samples bound the KL divergence between the sample and the true posterior by `err` with
probability 1 - delta when (Fox 2003 eq. 10, Wilson-Hilferty approximation of the chi-square quantile)

    n = (k - 1) / (2 err) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z)^3

with z the upper 1 - delta quantile of the standard normal. nav2 passes its pf_z parameter (default 0.99) as z
itself, not as a probability; we do the same so nav2 parameter files give nav2's particle counts.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from prism_loc.geometry import wrap_angle

BIN_SIZE_XY = 0.5  # m
BIN_SIZE_YAW = np.deg2rad(10.0)  # rad
YAW_BINS = 36  # 2 pi / 10 deg
_OFFSET = 1 << 20  # bins; keeps x, y bin numbers positive for maps up to 500 km across
_SPAN = 1 << 21


def bin_coordinates(poses: np.ndarray) -> np.ndarray:
    """(N, 3) int64 bin numbers (x, y, yaw) of poses; yaw bins are wrapped to 0 .. 35."""
    kernels = _kernels()
    if kernels is not None and poses.ndim == 2 and poses.dtype == np.float64 and len(poses) > 0:
        return kernels.bin_coordinates(np.ascontiguousarray(poses), BIN_SIZE_XY, BIN_SIZE_YAW, YAW_BINS)
    return bin_coordinates_numpy(poses)


def bin_coordinates_numpy(poses: np.ndarray) -> np.ndarray:
    """The numpy reference of `bin_coordinates` (the same integers)."""
    kx = np.floor(poses[:, 0] / BIN_SIZE_XY).astype(np.int64)
    ky = np.floor(poses[:, 1] / BIN_SIZE_XY).astype(np.int64)
    # nav2 bins the unwrapped yaw; wrapping first keeps one heading in one bin whatever its history.
    kt = np.floor((wrap_angle(poses[:, 2]) + np.pi) / BIN_SIZE_YAW).astype(np.int64)
    return np.stack([kx, ky, np.clip(kt, 0, YAW_BINS - 1)], axis=-1)


def encode_bins(bins: np.ndarray) -> np.ndarray:
    """(N,) int64 one key per bin (x, y, yaw) for sorting and searching."""
    return ((bins[..., 0] + _OFFSET) * _SPAN + (bins[..., 1] + _OFFSET)) * YAW_BINS + bins[..., 2]


def kld_sample_limit(
    k: np.ndarray | int, pf_err: float, pf_z: float, min_particles: int, max_particles: int
) -> np.ndarray:
    """Samples needed with k occupied bins (nav2 pf_resample_limit), clamped to [min, max]; k <= 1 gives max."""
    k = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + np.sqrt(b) * pf_z
    n = np.ceil(km1 / (2.0 * pf_err) * x**3)
    n = np.clip(n, min_particles, max_particles)
    return np.where(k <= 1, max_particles, n).astype(np.int64)


def kld_sample_count(keys: np.ndarray, pf_err: float, pf_z: float, min_particles: int, max_particles: int) -> int:
    """How many of the candidate samples (in draw order, bin keys (M,)) KLD sampling keeps.

    nav2 draws one sample at a time and stops as soon as count > limit(bins occupied so far) (pf_update_resample);
    here the occupied-bin count of every prefix comes all at once (`occupied_bins`), and the limit is evaluated
    once per distinct count (the same elementwise numbers as on every prefix).
    """
    m = len(keys)
    if m == 0:
        return 0
    occupied = occupied_bins(keys)
    limits = _limit_table(pf_err, pf_z, min_particles, max_particles, m)[: occupied[-1]]
    stop = np.flatnonzero(np.arange(1, m + 1) > limits[occupied - 1])
    return int(stop[0] + 1) if len(stop) else m


@lru_cache(maxsize=8)
def _limit_table(pf_err: float, pf_z: float, min_particles: int, max_particles: int, size: int) -> np.ndarray:
    """Read-only `kld_sample_limit` of k = 1 .. size, computed once per setting: elementwise, so its first j entries
    are the bits of the limits of 1 .. j (the resampling asks at every update, issue 22)."""
    table = kld_sample_limit(np.arange(1, size + 1), pf_err, pf_z, min_particles, max_particles)
    table.flags.writeable = False
    return table


def occupied_bins(keys: np.ndarray) -> np.ndarray:
    """(M,) int64 number of distinct keys in keys[: i + 1] for every i: by hashing with numba when it is installed
    (`kld_numba`, linear), else from the first occurrence of each key (`np.unique`, a sort). Integers: equal."""
    kernels = _kernels()
    if kernels is not None:
        return kernels.occupied_bins(np.ascontiguousarray(keys, dtype=np.int64))
    return occupied_bins_numpy(keys)


def occupied_bins_numpy(keys: np.ndarray) -> np.ndarray:
    """The numpy reference of `occupied_bins`."""
    _, first = np.unique(keys, return_index=True)
    is_new = np.zeros(len(keys), dtype=np.int64)
    is_new[first] = 1
    return np.cumsum(is_new)


@lru_cache(maxsize=1)
def _kernels():
    """The kld_numba module, or None without numba (imported on the first resampling only)."""
    try:
        from prism_loc.mcl import kld_numba
    except ImportError:
        return None
    return kld_numba

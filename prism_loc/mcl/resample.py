"""Resampling: low-variance draws, KLD-adaptive size and augmented-MCL random injection, vectorised.

nav2 draws one sample at a time with a naive multinomial sampler, because "can't (easily) combine low-variance
sampler with KLD adaptive sampling" (nav2_amcl/src/pf/pf.c, pf_update_resample). We can: draw max_particles
with the low-variance sampler (Thrun et al. table 4.4), shuffle them, and keep the prefix KLD sampling asks for.
Any prefix of a random permutation is a uniform random subset, so every particle keeps its expected share
n * w_i, with the low-variance sampler's smaller spread. beluga builds the same from views
(beluga/views/random_intersperse.hpp, beluga/views/take_while_kld.hpp).
"""

from __future__ import annotations

import numpy as np

from prism_loc.mcl.kld import (
    _OFFSET,
    _SPAN,
    BIN_SIZE_XY,
    BIN_SIZE_YAW,
    YAW_BINS,
    _limit_table,
    bin_coordinates,
    encode_bins,
    kld_sample_count,
)
from prism_loc.mcl.recovery import RandomPoseSampler
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.mcl.resample_numba")


def effective_sample_size(weights: np.ndarray) -> float:
    """1 / sum w^2 of normalised weights (Liu 1996); N for equal weights, 1 for a single carrier."""
    return float(1.0 / np.sum(np.square(weights)))


def low_variance_resample(weights: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count,) indices drawn with one random offset and equal strides (Thrun et al. table 4.4)."""
    return _low_variance_indices(weights, count, rng.random())


def _low_variance_indices(weights: np.ndarray, count: int, offset: float) -> np.ndarray:
    cumulative = np.cumsum(weights, dtype=np.float64)
    cumulative /= cumulative[-1]
    pointers = (offset + np.arange(count)) / count
    return np.minimum(np.searchsorted(cumulative, pointers, side="right"), len(weights) - 1)


def kld_resample(
    particles: np.ndarray,
    weights: np.ndarray,
    rng: np.random.Generator,
    *,
    min_particles: int,
    max_particles: int,
    pf_err: float,
    pf_z: float,
    random_fraction: float = 0.0,
    random_poses: RandomPoseSampler | None = None,
) -> tuple[np.ndarray, int, np.ndarray]:
    """A new, equally weighted particle set of KLD-adaptive size, how many of its particles are random, and their
    KLD bins (n, 3) (the clustering of the estimate reuses them).

    `random_fraction` is augmented MCL's max(0, 1 - w_fast / w_slow) (Thrun et al. table 8.3): each candidate is
    replaced by a random pose from `random_poses(count, rng)` with that probability, as nav2 does per sample.
    """
    kernels = _switch.kernels()
    fast = kernels is not None and _fits_kernels(particles, weights)
    offset = rng.random()  # the draws: numpy Generator calls in this order, whichever path runs
    order = rng.permutation(max_particles)
    if fast:
        candidates = kernels.low_variance_gather(particles, weights, offset, order)
    else:
        candidates = particles[_low_variance_indices(weights, max_particles, offset)[order]]  # one gather
    injected = np.zeros(max_particles, dtype=bool)
    if random_fraction > 0.0 and random_poses is not None:
        injected = rng.random(max_particles) < random_fraction
        if injected.any():
            candidates[injected] = random_poses(int(injected.sum()), rng)
    if fast and candidates.dtype == np.float64:
        limits = _limit_table(pf_err, pf_z, min_particles, max_particles, max_particles)
        n, bins = kernels.kld_prefix(candidates, BIN_SIZE_XY, BIN_SIZE_YAW, YAW_BINS, _OFFSET, _SPAN, limits)
    else:
        bins = bin_coordinates(candidates)
        n = kld_sample_count(encode_bins(bins), pf_err, pf_z, min_particles, max_particles)
    return candidates[:n], int(injected[:n].sum()), bins[:n]


def all_near_mean(particles: np.ndarray, distance: float) -> bool:
    """Every particle (N, 3) within `distance` of their mean in x and in y (filter.converged); numba's one pass
    (`resample_numba.converged`, the same sums) where it imports and the particles are C-contiguous float64."""
    kernels = _switch.kernels()
    if kernels is not None and len(particles) and _fits_kernels(particles, particles[:, 0]):
        return bool(kernels.converged(particles, float(distance)))
    spread = np.abs(particles[:, :2] - particles[:, :2].mean(axis=0))
    return bool(np.all(spread <= distance))


def _fits_kernels(particles: np.ndarray, weights: np.ndarray) -> bool:
    """The kernels take C-contiguous float64 (N, 3) particles and (N,) weights, N > 0 (else the numpy path)."""
    return (
        particles.dtype == np.float64
        and particles.ndim == 2
        and particles.shape[1] == 3
        and particles.flags.c_contiguous
        and weights.dtype == np.float64
        and weights.ndim == 1
        and len(weights) == len(particles) > 0
    )

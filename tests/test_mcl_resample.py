"""Low-variance resampling, the KLD prefix, random injection and the effective sample size."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.mcl.kld import bin_coordinates
from prism_loc.mcl.resample import effective_sample_size, kld_resample, low_variance_resample


def test_low_variance_resampling_gives_exact_counts_when_n_w_is_integral():
    weights = np.array([0.5, 0.25, 0.125, 0.125])
    for seed in range(20):
        idx = low_variance_resample(weights, 8, np.random.default_rng(seed))
        np.testing.assert_array_equal(np.bincount(idx, minlength=4), [4, 2, 1, 1])


def test_low_variance_counts_are_floor_or_ceil_and_right_on_average():
    weights = np.array([0.3, 0.7])  # 5 draws: expected 1.5 and 3.5
    counts = np.array(
        [np.bincount(low_variance_resample(weights, 5, np.random.default_rng(s)), minlength=2) for s in range(400)]
    )
    assert set(counts[:, 0]) <= {1, 2} and set(counts[:, 1]) <= {3, 4}
    # Each count is 1.5 +- 0.5 (a Bernoulli(0.5) away from 1), so the mean of 400 has standard error 0.025.
    assert abs(counts[:, 0].mean() - 1.5) < 4 * 0.025


def test_kld_prefix_keeps_every_particle_s_expected_share():
    # Four particles in four separate bins, weights w; KLD with k = 4 asks for limit 52 (err 0.05, z 0.99) < min 100,
    # so 101 of the 1000 shuffled low-variance draws are kept: a uniform subset, E[count_i] = 101 w_i.
    particles = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [5.0, 5.0, 0.0]])
    w = np.array([0.4, 0.3, 0.2, 0.1])
    runs = 300
    counts = np.zeros((runs, 4))
    for seed in range(runs):
        kept, injected, _ = kld_resample(
            particles, w, np.random.default_rng(seed), min_particles=100, max_particles=1000, pf_err=0.05, pf_z=0.99
        )
        assert len(kept) == 101 and injected == 0
        counts[seed] = [(kept == p).all(axis=1).sum() for p in particles]
    # Hypergeometric spread of one run: var = n w (1 - w) (M - n) / (M - 1); the mean of `runs` has var / runs.
    n, m = 101, 1000
    se = np.sqrt(n * w * (1 - w) * (m - n) / (m - 1) / runs)
    assert np.all(np.abs(counts.mean(axis=0) - n * w) < 4 * se), counts.mean(axis=0)


def test_random_injection_replaces_candidates_with_the_given_poses():
    particles = np.zeros((10, 3))
    w = np.full(10, 0.1)
    far = lambda count, rng: np.column_stack([np.full(count, 50.0), rng.random(count), np.zeros(count)])  # noqa: E731
    kept, injected, bins = kld_resample(
        particles, w, np.random.default_rng(0), min_particles=10, max_particles=10, pf_err=0.05, pf_z=0.99,
        random_fraction=1.0, random_poses=far,
    )  # fmt: skip
    assert injected == 10 and np.all(kept[:, 0] == 50.0)
    np.testing.assert_array_equal(bins, bin_coordinates(kept))  # handed on to the clustering


def test_effective_sample_size():
    assert effective_sample_size(np.full(50, 0.02)) == pytest.approx(50.0)
    assert effective_sample_size(np.array([0.5, 0.5, 0.0, 0.0])) == pytest.approx(2.0)
    assert effective_sample_size(np.array([1.0, 0.0])) == pytest.approx(1.0)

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


def test_numba_resampling_gives_numpy_s_particles_bins_and_draws_bit_for_bit():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.mcl import resample

    assert resample._switch.kernels() is not None
    src = np.random.default_rng(7)
    sampler = lambda count, rng: rng.uniform(-20.0, 20.0, (count, 3))  # noqa: E731
    cases = [  # particles, weights, min, max, random fraction
        (src.normal([3.0, -2.0, 0.0], [0.4, 0.4, 0.3], (600, 3)), src.random(600), 500, 2000, 0.0),
        (src.normal(0.0, [30.0, 30.0, 9.0], (3000, 3)), src.random(3000) ** 8, 100, 5000, 0.3),  # every prefix
        (np.zeros((5, 3)), np.array([0.0, 0.0, 1.0, 0.0, 0.0]), 10, 50, 0.0),  # one bin: k <= 1 keeps max
        (src.normal(0.0, 1.0, (40, 3)), np.r_[np.zeros(39), 1e-300], 1, 64, 0.9),  # zeros, a tiny carrier
        (src.normal(0.0, 1.0, (1, 3)), np.ones(1), 1, 1, 0.0),
    ]
    for particles, w, lo, hi, fraction in cases:
        kw = dict(min_particles=lo, max_particles=hi, pf_err=0.05, pf_z=0.99, random_fraction=fraction)
        runs = []
        for use in (False, True):
            previous = resample._switch.use(use)
            try:
                rng = np.random.default_rng(11)
                runs.append((*kld_resample(particles, w, rng, random_poses=sampler, **kw), rng.random()))
            finally:
                resample._switch.use(previous)
        (ref_kept, ref_injected, ref_bins, ref_next), (kept, injected, bins, following) = runs
        assert kept.tobytes() == ref_kept.tobytes() and kept.shape == ref_kept.shape
        assert injected == ref_injected and following == ref_next  # the same draws, in the same order
        assert bins.dtype == ref_bins.dtype and bins.tobytes() == ref_bins.tobytes()
        assert lo <= len(kept) <= hi


def test_numba_low_variance_draws_break_ties_as_numpy_s_searchsorted():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.mcl import resample

    # Dyadic weights and offset 0: pointers i / 8 land exactly on the cumulative sums 0.5, 0.75, 0.875, 1.
    particles = np.arange(12.0).reshape(4, 3)
    for w in (np.array([0.5, 0.25, 0.125, 0.125]), np.array([0.0, 0.5, 0.0, 0.5]), np.array([2.0, 0.0, 0.0, 2.0])):
        for offset in (0.0, 0.5, np.nextafter(1.0, 0.0)):
            order = np.arange(8)[::-1].copy()
            got = resample._switch.kernels().low_variance_gather(particles, w, offset, order)
            want = particles[resample._low_variance_indices(w, 8, offset)[order]]
            assert got.tobytes() == want.tobytes(), (w, offset)


def test_numba_convergence_check_agrees_with_numpy_s_mean_and_bound():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.mcl import resample
    from prism_loc.mcl.filter import converged

    rng = np.random.default_rng(3)
    clouds = [rng.normal([1e3, -250.0, 0.0], [s, s, 1.0], (n, 3)) for n in (1, 9, 500, 2000) for s in (0.1, 0.2, 0.3)]
    clouds += [np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 0.0], [0.0, 1.0 + 1e-15, 0.0]])]
    got = [converged(c) for c in clouds]
    previous = resample._switch.use(False)
    try:
        want = [converged(c) for c in clouds]
    finally:
        resample._switch.use(previous)
    assert got == want
    assert got[-2:] == [True, False]  # 0.5 m from the mean is converged (<=), a hair more is not
    assert 0 < sum(got) < len(got)

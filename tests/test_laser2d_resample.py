"""KLD sample counts against Fox's formula, low-variance resampling, random injection, clustering, ESS."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.laser2d.clustering import cluster_particles
from prism_loc.laser2d.kld import bin_coordinates, encode_bins, kld_sample_count, kld_sample_limit
from prism_loc.laser2d.policies import AugmentedRecovery, EveryN, moved_enough
from prism_loc.laser2d.resample import effective_sample_size, kld_resample, low_variance_resample


def test_kld_limit_matches_fox_2003_eq_10():
    # n = (k-1)/(2 err) * (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z)^3, rounded up.
    # k = 2, err 0.05, z 0.99: b = 2/9 = 0.222222, x = 1 - 0.222222 + 0.471405 * 0.99 = 1.244468, x^3 = 1.927310,
    #   n = 1 / 0.1 * 1.927310 = 19.27 -> 20.
    # k = 10: b = 2/81 = 0.024691, x = 1 - 0.024691 + 0.157135 * 0.99 = 1.130873, x^3 = 1.446274,
    #   n = 9 / 0.1 * 1.446274 = 130.16 -> 131.
    # k = 100, z = 2.326 (delta = 0.01): n = 99 / 0.1 * 1.360091 = 1346.49 -> 1347.
    assert kld_sample_limit(2, 0.05, 0.99, 1, 100_000) == 20
    assert kld_sample_limit(10, 0.05, 0.99, 1, 100_000) == 131
    assert kld_sample_limit(100, 0.05, 2.326, 1, 100_000) == 1347
    # Clamps: to min_particles, to max_particles, and nav2's "k <= 1 needs max_particles".
    np.testing.assert_array_equal(kld_sample_limit(np.array([10, 100, 1]), 0.05, 0.99, 500, 1000), [500, 1000, 1000])


def test_kld_sample_count_stops_like_nav2():
    # Candidates fill 10 bins, then repeat them: after the 10th, limit = 131, so nav2 stops at count 132 > 131.
    bins = np.tile(np.arange(10), 100)
    keys = encode_bins(np.stack([bins, np.zeros_like(bins), np.zeros_like(bins)], axis=-1))
    assert kld_sample_count(keys, 0.05, 0.99, 1, 1000) == 132
    assert kld_sample_count(keys, 0.05, 0.99, 200, 1000) == 201  # min_particles 200 -> stop at 201
    assert kld_sample_count(keys[:50], 0.05, 0.99, 1, 1000) == 50  # never satisfied: all candidates


def test_bins_are_half_metres_and_ten_degrees_with_wrapped_yaw():
    poses = np.array([[0.26, -0.01, -np.pi], [0.74, 0.49, np.pi - 1e-9], [1.0, 0.0, 3 * np.pi - 1e-9]])
    np.testing.assert_array_equal(bin_coordinates(poses), [[0, -1, 0], [1, 0, 35], [2, 0, 35]])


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


def test_recovery_averages_follow_nav2():
    r = AugmentedRecovery()
    r.update(0.01, alpha_slow=0.001, alpha_fast=0.1)  # the first value seeds both averages
    assert (r.w_slow, r.w_fast, r.random_fraction()) == (0.01, 0.01, 0.0)
    r.update(0.001, alpha_slow=0.001, alpha_fast=0.1)
    # w_slow = 0.01 + 0.001 (0.001 - 0.01) = 0.009991; w_fast = 0.01 + 0.1 (0.001 - 0.01) = 0.0091
    assert r.w_slow == pytest.approx(0.009991) and r.w_fast == pytest.approx(0.0091)
    assert r.random_fraction() == pytest.approx(1 - 0.0091 / 0.009991)
    r.reset()
    assert r.random_fraction() == 0.0


def test_update_gate_and_every_n():
    old = np.array([1.0, 1.0, 0.0])
    assert not moved_enough(old, old + [0.2, 0.2, 0.1], 0.25, 0.2)  # per axis, as nav2: 0.2 < 0.25
    assert moved_enough(old, old + [0.0, -0.3, 0.0], 0.25, 0.2)
    assert moved_enough(np.array([0, 0, 3.1]), np.array([0, 0, -3.1]), 0.25, 0.05)  # 0.083 rad across +-pi
    every = EveryN()
    assert [every(3) for _ in range(6)] == [False, False, True, False, False, True]


def test_clusters_heaviest_first_with_weighted_statistics():
    rng = np.random.default_rng(2)
    a = np.column_stack([rng.normal(0.0, 0.05, 300), rng.normal(0.0, 0.05, 300), rng.normal(0.0, 0.02, 300)])
    b = np.column_stack([rng.normal(5.0, 0.05, 200), rng.normal(5.0, 0.05, 200), rng.normal(1.0, 0.02, 200)])
    poses = np.vstack([b, a])
    w = np.concatenate([np.full(200, 0.4 / 200), np.full(300, 0.6 / 300)])
    clusters = cluster_particles(poses, w)
    assert clusters.count == 2
    np.testing.assert_allclose(clusters.weights, [0.6, 0.4])
    np.testing.assert_allclose(clusters.means[0, :2], a[:, :2].mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(clusters.covariances[0, :2, :2], np.cov(a[:, :2].T, bias=True), atol=1e-12)
    resultant = np.hypot(np.cos(a[:, 2]).mean(), np.sin(a[:, 2]).mean())
    assert clusters.covariances[0, 2, 2] == pytest.approx(-2 * np.log(resultant), rel=1e-9)
    assert np.all(clusters.labels[200:] == 0) and np.all(clusters.labels[:200] == 1)


def test_a_cluster_across_plus_minus_pi_stays_one_with_its_mean_at_pi():
    yaw = np.array([np.pi - 0.01, -np.pi + 0.01, np.pi - 0.02, -np.pi + 0.02])
    poses = np.column_stack([np.full(4, 1.1), np.full(4, 1.1), yaw])
    clusters = cluster_particles(poses, np.full(4, 0.25))
    assert clusters.count == 1
    assert abs(abs(clusters.means[0, 2]) - np.pi) < 1e-9


def test_effective_sample_size():
    assert effective_sample_size(np.full(50, 0.02)) == pytest.approx(50.0)
    assert effective_sample_size(np.array([0.5, 0.5, 0.0, 0.0])) == pytest.approx(2.0)
    assert effective_sample_size(np.array([1.0, 0.0])) == pytest.approx(1.0)


def test_kld_count_agrees_with_nav2_s_sample_by_sample_loop():
    # pf_update_resample: insert one sample at a time, stop once count > pf_resample_limit(leaf count).
    rng = np.random.default_rng(11)
    poses = np.column_stack([rng.normal(0, 0.4, 5000), rng.normal(0, 0.4, 5000), rng.normal(0, 0.2, 5000)])
    keys = encode_bins(bin_coordinates(poses))
    # The cases stop at 1439, at the cap 5000 and at 162 samples.
    for err, z, lo, hi in [(0.05, 0.99, 100, 5000), (0.01, 2.326, 500, 5000), (0.2, 0.99, 10, 300)]:
        seen, count = set(), 0
        for key in keys[:hi]:
            seen.add(int(key))
            count += 1
            if count > kld_sample_limit(len(seen), err, z, lo, hi):
                break
        assert kld_sample_count(keys[:hi], err, z, lo, hi) == count

"""KLD histogram bins and sample counts against Fox 2003 eq. 10 and nav2's sample-by-sample loop."""

from __future__ import annotations

import numpy as np

from prism_loc.mcl.kld import bin_coordinates, encode_bins, kld_sample_count, kld_sample_limit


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


def test_kld_sample_count_uses_the_limits_of_every_bin_count_it_reaches():
    # kld_sample_count reads the limits from a table computed once per setting: the same counts as evaluating
    # kld_sample_limit afresh for every prefix, for spreads that occupy 1 to ~1000 bins.
    rng = np.random.default_rng(8)
    for spread in (0.01, 0.3, 1.0, 3.0, 20.0):
        keys = encode_bins(bin_coordinates(rng.normal(0.0, spread, (2000, 3))))
        occupied = np.array([len(set(keys[: i + 1].tolist())) for i in range(len(keys))])
        limits = kld_sample_limit(occupied, 0.05, 0.99, 500, 2000)
        expected = next((i + 1 for i in range(len(keys)) if i + 1 > limits[i]), len(keys))
        assert kld_sample_count(keys, 0.05, 0.99, 500, 2000) == expected

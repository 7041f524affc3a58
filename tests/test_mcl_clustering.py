"""Clusters of occupied KLD bins: heaviest first, weighted statistics, one cluster across +-pi."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.mcl import clustering
from prism_loc.mcl.clustering import cluster_particles
from prism_loc.mcl.kld import bin_coordinates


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


def _random_clouds(rng: np.random.Generator, n: int) -> np.ndarray:
    """n poses around 1-5 centres with spreads from a few cm (one bin) to 3 m (many touching bins), yaw across +-pi."""
    k = int(rng.integers(1, 6))
    centres = rng.uniform(-20.0, 20.0, (k, 3))
    spread = rng.uniform(0.05, 3.0, k)[rng.integers(0, k, n), None]
    return centres[rng.integers(0, k, n)] + rng.normal(0.0, 1.0, (n, 3)) * spread * np.array([1.0, 1.0, 0.5])


def test_numba_labels_and_statistics_equal_the_numpy_reference_exactly(monkeypatch):
    pytest.importorskip("numba")
    rng = np.random.default_rng(7)
    for n in [1, 2, 3, *rng.integers(4, 3000, 60)]:
        poses = _random_clouds(rng, int(n))
        weights = rng.random(len(poses))
        weights /= weights.sum()
        bins = bin_coordinates(poses)
        labels, count = clustering.bin_cluster_labels(bins)
        reference_labels, reference_count = clustering.bin_cluster_labels_numpy(bins)
        assert count == reference_count
        np.testing.assert_array_equal(labels, reference_labels)  # also the order scipy numbers components in
        fast = cluster_particles(poses, weights, bins)
        with monkeypatch.context() as patch:
            patch.setattr(clustering, "_kernels", lambda: None)  # the numpy path
            reference = cluster_particles(poses, weights, bins)
        for field in ("weights", "means", "covariances", "labels"):
            np.testing.assert_array_equal(getattr(fast, field), getattr(reference, field))  # bit for bit


def test_one_cluster_on_floats_gives_the_array_statistics_bytes():
    rng = np.random.default_rng(21)
    labels = np.zeros(50, dtype=np.int64)
    cases = [rng.normal(0.0, 1.0, (8, 1)) * [[1.0], [30.0], [30.0], [1.0], [1.0], [900.0], [900.0], [900.0]]]
    cases += [np.abs(rng.normal(0.0, 1.0, (8, 1))) for _ in range(20)]
    cases += [
        np.zeros((8, 1)),
        np.full((8, 1), np.nan),
        np.array([[1.0], [2.0], [3.0], [0.0], [0.0], [4.0], [9.0], [6.0]]),
    ]
    for sums in cases:  # the last: mean cos and sin 0 (resultant clipped at 1e-300), cxx and cyy exactly 0
        fast = clustering._one_cluster(sums[:, 0].tolist(), labels)
        reference = clustering._clusters(sums, 1, labels)
        for field in ("weights", "means", "covariances", "labels"):
            a, b = getattr(fast, field), getattr(reference, field)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), (field, sums.ravel())

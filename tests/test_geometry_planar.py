"""geometry.compose and inverse: one pose (Python floats) gives the bits of the same pose among many (numpy)."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.geometry import compose, inverse


def _poses(seed: int, n: int = 20000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.normal(0, 50, n), rng.normal(0, 50, n), rng.uniform(-20, 20, n)])
    poses[:100, 2] = [np.pi, -np.pi, 0.0, -0.0] * 25  # the wrap's edges
    return poses


def test_compose_of_two_poses_is_the_array_path_bit_for_bit():
    a, b = _poses(5), _poses(6)
    b[:50, 2] = np.pi  # pi + pi wraps to -pi; -pi + pi to 0
    one = np.array([compose(p, q) for p, q in zip(a, b, strict=True)])
    assert one.tobytes() == compose(a, b).tobytes()
    assert np.all((one[:, 2] >= -np.pi) & (one[:, 2] < np.pi))


def test_inverse_of_one_pose_is_the_array_path_bit_for_bit():
    a = _poses(7)
    one = np.array([inverse(p) for p in a])
    assert one.tobytes() == inverse(a).tobytes()
    np.testing.assert_allclose(compose(a[5], one[5]), [0.0, 0.0, 0.0], atol=1e-12)


def test_compose_each_gives_compose_s_bytes():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc import geometry

    assert geometry._switch.kernels() is not None
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-1e3, 1e3, 5000), rng.normal(0.0, 3.0, 5000), rng.uniform(-40, 40, 5000)])
    poses[:4, 2] = [np.pi, -np.pi, np.nextafter(np.pi, 0.0), 0.0]  # headings on the wrap
    for b in ([0.2, -0.05, 0.01], [0.0, 0.0, np.pi], [-3.0, 2.0, -7.5]):
        for a in (poses, poses[::3], np.asfortranarray(poses)):
            got = geometry.compose_each(a, np.array(b))
            assert got.shape == (len(a), 3) and got.tobytes() == geometry.compose(a, b).tobytes(), b
    previous = geometry._switch.use(False)
    try:
        np.testing.assert_array_equal(geometry.compose_each(poses, b), geometry.compose(poses, b))
    finally:
        geometry._switch.use(previous)

"""Preprocessing on hand-built clouds: crop bounds, voxel counts and which point each voxel keeps, the seeded
subsample's determinism and uniformity, and the pipeline's order."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from prism_loc.cloud import height_mask, preprocess, random_subsample, range_mask, voxel_downsample


def test_range_and_height_crops_are_half_open() -> None:
    points = np.array([[0.5, 0, 0], [0, 1.0, 0], [0, 0, -2.0], [30.0, 40.0, 0], [0, 100.0, 0]])  # |p| 0.5 1 2 50 100
    np.testing.assert_array_equal(range_mask(points, 1.0, 100.0), [False, True, True, True, False])
    np.testing.assert_array_equal(height_mask(points, -2.0, 0.0), [False, False, True, False, False])


def test_voxel_keeps_the_first_point_of_each_voxel_including_negative_cells() -> None:
    # leaf 0.5: cells (0,0,0) (0,0,0) (1,0,0) (-1,0,0) (1,0,0) (-1,-1,-1) -> first of each: 0, 2, 3, 5
    points = np.array(
        [[0.1, 0.1, 0.1], [0.2, 0.3, 0.4], [0.6, 0.1, 0.1], [-0.1, 0.0, 0.0], [0.55, 0.45, 0.1], [-0.2, -0.2, -0.2]]
    )
    np.testing.assert_array_equal(voxel_downsample(points, 0.5), [0, 2, 3, 5])
    # reversed, the cells are (-1,-1,-1) (1,0,0) (-1,0,0) (1,0,0) (0,0,0) (0,0,0): input order decides
    np.testing.assert_array_equal(voxel_downsample(points[::-1], 0.5), [0, 1, 2, 4])


def test_voxel_counts_on_a_lattice() -> None:
    # 10 x 10 x 10 points at 0.05 + 0.1 i m (cell centres, away from voxel edges), shuffled.
    axis = 0.05 + 0.1 * np.arange(10)
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(4)
    points = lattice[rng.permutation(len(lattice))]
    assert len(voxel_downsample(points, 0.1)) == 1000  # one point per voxel
    kept = voxel_downsample(points, 0.2)
    assert len(kept) == 125  # 5 x 5 x 5 voxels of 2 x 2 x 2 points
    cells = np.floor(points / 0.2).astype(int)
    for i in kept[:20]:  # each kept index is the first in its voxel
        assert np.flatnonzero((cells == cells[i]).all(axis=1))[0] == i
    assert len(voxel_downsample(points, 1.0)) == 1  # all in [0, 1)^3
    assert np.all(np.diff(kept) > 0)


def test_voxels_over_a_huge_extent_take_the_row_path_with_the_same_answer() -> None:
    # 1e15 m apart with a 1 mm leaf: 1e18 cells per axis, beyond one int64 key.
    points = np.array([[0.0, 0, 0], [1e15, 0, 0], [0.0004, 0, 0], [1e15, 1e15, 1e15], [0.0, 0.0015, 0]])
    np.testing.assert_array_equal(voxel_downsample(points, 1e-3), [0, 1, 3, 4])


def test_random_subsample_is_seeded_sorted_and_uniform() -> None:
    a = random_subsample(1000, 50, np.random.default_rng(42))
    b = random_subsample(1000, 50, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 50 and np.all(np.diff(a) > 0)
    assert not np.array_equal(a, random_subsample(1000, 50, np.random.default_rng(43)))
    np.testing.assert_array_equal(random_subsample(7, 50, np.random.default_rng(0)), np.arange(7))
    # Each of 100 points is drawn with probability 10/100: over 2000 draws 200 times, std sqrt(2000 .1 .9) = 13.4.
    rng = np.random.default_rng(9)
    counts = np.bincount(np.concatenate([random_subsample(100, 10, rng) for _ in range(2000)]), minlength=100)
    assert np.abs(counts - 200).max() < 5 * 13.4


def test_preprocess_crops_then_voxels_then_draws_and_keeps_times_aligned() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-10, 10, (5000, 3))
    times = np.linspace(0.0, 0.1, 5000)
    idx = preprocess(points, min_range=1.0, max_range=8.0, z_min=-1.0, z_max=2.0, leaf_size=1.0)
    r = np.linalg.norm(points[idx], axis=1)
    assert np.all((r >= 1.0) & (r < 8.0)) and np.all((points[idx, 2] >= -1) & (points[idx, 2] < 2))
    cells = np.floor(points[idx] / 1.0)
    assert len(np.unique(cells, axis=0)) == len(idx)  # one per voxel
    np.testing.assert_array_equal(times[idx], np.linspace(0.0, 0.1, 5000)[idx])
    capped = preprocess(points, max_range=8.0, leaf_size=1.0, max_points=100, rng=np.random.default_rng(3))
    assert len(capped) == 100 and set(capped) <= set(preprocess(points, max_range=8.0, leaf_size=1.0))
    with pytest.raises(ValueError, match="explicit rng"):
        preprocess(points, max_points=10)
    with pytest.raises(ValueError, match="leaf_size must be > 0"):
        voxel_downsample(points, 0.0)


def test_the_cloud_package_needs_numpy_only() -> None:
    import subprocess
    import sys

    code = "import sys, prism_loc.cloud; print(sorted(m for m in ('viser', 'scipy', 'open3d') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_numba_voxel_downsample_keeps_numpys_points() -> None:
    pytest.importorskip("numba", reason="numba is optional; without it voxel_downsample runs numpy only")
    module = importlib.import_module("prism_loc.cloud.preprocess")  # the package exports the function by this name

    rng = np.random.default_rng(5)
    # a sweep-like cloud: many points per 0.1 m voxel near the sensor, one per voxel far out, negative cells too
    clouds = [rng.normal(0.0, 3.0, (14400, 3)), rng.uniform(-50.0, 50.0, (3000, 3)), np.zeros((7, 3)), np.zeros((0, 3))]
    clouds += [np.r_[clouds[1][:50], [[np.nan, 0.0, 0.0]]], np.array([[0.0, 0.0, 0.0], [1e9, -1e9, 1e9], [1e-4, 0, 0]])]
    for points in clouds:
        previous = module.use_numba(False)
        try:
            expected = voxel_downsample(points, 0.1)
        finally:
            module.use_numba(previous)
        kept = voxel_downsample(points, 0.1)
        np.testing.assert_array_equal(kept, expected)
        assert kept.dtype == expected.dtype
    # at 0.5 m the 14,400-point cloud's box has 50 x 45 x 50 cells (<= 4 n + DIRECT_CELLS): a flag per cell, not the
    # hash set; at 2 m, 13 x 12 x 13
    from prism_loc.cloud import voxel_numba

    cells = np.floor(clouds[0] / 0.5)
    total = float(np.prod(cells.max(axis=0) - cells.min(axis=0) + 1))
    assert voxel_numba.DIRECT_CELLS < total <= 4 * len(clouds[0]) + voxel_numba.DIRECT_CELLS
    for leaf in (0.5, 2.0):
        previous = module.use_numba(False)
        try:
            expected = voxel_downsample(clouds[0], leaf)
        finally:
            module.use_numba(previous)
        np.testing.assert_array_equal(voxel_downsample(clouds[0], leaf), expected)
    assert 1000 < len(voxel_downsample(clouds[0], 0.1)) < len(clouds[0])  # voxels shared and voxels alone


def test_crop_and_mount_by_numba_gives_numpys_indices_and_bits() -> None:
    # crop_numba's range and products mirror numpy's norm and BLAS's (its docstring): the same kept points, the
    # same float64 coordinates to the bit, signs of zeros included, for float32 and float64 sweeps; points exactly
    # on the 1 m and 60 m bounds stay half-open (1 m kept, 60 m dropped) as range_mask has them.
    pytest.importorskip("numba", reason="numba is optional; without it crop_and_mount runs numpy only")
    module = importlib.import_module("prism_loc.cloud.preprocess")
    from prism_loc.geometry import quaternion_to_matrix

    rng = np.random.default_rng(8)
    points = rng.normal(0.0, 25.0, (5000, 3))
    points[:4] = [[1.0, 0, 0], [0, 60.0, 0], [0, 0, -0.0], [-0.0, 0.0, 0.5]]
    rotation = quaternion_to_matrix(np.array([0.02, -0.7, 0.1, 0.7]) / np.linalg.norm([0.02, -0.7, 0.1, 0.7]))
    for cloud in (points, points.astype(np.float32)):
        previous = module.use_numba(False)
        try:
            expected = module.crop_and_mount(cloud, 1.0, 60.0, rotation, [0.3, 0.0, 1.2])
        finally:
            module.use_numba(previous)
        got = module.crop_and_mount(cloud, 1.0, 60.0, rotation, [0.3, 0.0, 1.2])
        np.testing.assert_array_equal(got[0], expected[0])
        assert np.array_equal(got[1], expected[1]) and np.array_equal(np.signbit(got[1]), np.signbit(expected[1]))
        assert got[0][0] == 0 and 1 not in got[0] and 3000 < len(got[0]) < 5000

"""Augmented MCL's averages (nav2 pf.c) and the free-space random-pose sampler."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.mcl.recovery import AugmentedRecovery, FreeSpaceSampler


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


def test_free_space_sampler_draws_only_inside_free_cells_with_uniform_yaw():
    # A 4 x 6 grid of 0.5 m cells at origin (1, 2): free cells are row 1 cols 2..3 and row 2 col 4; every pose
    # must land inside one of them, each free cell drawn about a third of the time (one draw in 3 per cell).
    data = np.full((4, 6), 100, dtype=np.int8)
    data[0, :] = -1  # unknown is not free
    data[1, 2:4] = 0
    data[2, 4] = 0
    grid = OccupancyGrid(data, 0.5, np.array([1.0, 2.0, 0.0]))
    poses = FreeSpaceSampler(grid)(3000, np.random.default_rng(0))
    assert poses.shape == (3000, 3)
    col = np.floor((poses[:, 0] - 1.0) / 0.5).astype(int)
    row = np.floor((poses[:, 1] - 2.0) / 0.5).astype(int)
    assert np.all(data[row, col] == 0)
    # Binomial(3000, 1/3): standard deviation sqrt(3000 * 1/3 * 2/3) = 25.8; allow 4 of them.
    _, counts = np.unique(row * 6 + col, return_counts=True)
    assert len(counts) == 3 and np.all(np.abs(counts - 1000) < 4 * 25.8)
    assert np.all(np.abs(poses[:, 2]) <= np.pi) and abs(poses[:, 2].mean()) < 4 * np.pi / np.sqrt(3 * 3000)


def test_free_space_sampler_downsampling_keeps_every_other_cell_and_an_empty_map_is_refused():
    grid = OccupancyGrid(np.zeros((4, 4), dtype=np.int8), 1.0, np.zeros(3))
    np.testing.assert_array_equal(FreeSpaceSampler(grid, downsample=True).cells, [[0, 0], [0, 2], [2, 0], [2, 2]])
    full = OccupancyGrid(np.full((2, 2), 100, dtype=np.int8), 1.0, np.zeros(3))
    with pytest.raises(UserError, match="no free cells"):
        FreeSpaceSampler(full)(1, np.random.default_rng(0))

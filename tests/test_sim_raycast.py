"""Ray casting against ranges worked out by hand on tiny maps, and against brute-force marching."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.sim.layout import LAYOUTS, build_layout
from prism_loc.sim.raycast import cast_rays, surfaces_through_cell_centres


def wall_map(origin=(0.0, 0.0, 0.0)) -> OccupancyGrid:
    """10 x 10 cells of 0.1 m; column 9 (x in [0.9, 1.0) in the grid frame) is a wall."""
    data = np.zeros((10, 10), dtype=np.int8)
    data[:, 9] = 100
    return OccupancyGrid(data, 0.1, np.array(origin))


def test_golden_ranges_on_a_wall_map():
    grid = wall_map()
    origin = np.array([[0.25, 0.25]] * 5)
    angles = np.array([0.0, np.pi / 4, np.pi, np.pi / 2, -np.pi / 4])
    ranges = cast_rays(grid, origin, angles, max_range=12.0)
    # 0 rad: from x = 0.25 to the wall face at x = 0.9: 0.65 m.
    # 45 deg: reaches x = 0.9 after 0.65 m along x, at y = 0.9 (still row 9, inside): 0.65 * sqrt(2) m.
    # pi: leaves the map at x = 0 without a hit; pi/2: along x = 0.25 up and out; -45 deg: out at y = 0.
    np.testing.assert_allclose(ranges[:2], [0.65, 0.65 * np.sqrt(2.0)], rtol=0, atol=1e-12)
    assert np.all(np.isinf(ranges[2:]))


def test_max_range_and_start_inside_a_wall():
    grid = wall_map()
    ranges = cast_rays(grid, np.array([[0.25, 0.25], [0.95, 0.5]]), np.array([0.0, 0.0]), max_range=0.6)
    # The wall is 0.65 m away, beyond the 0.6 m limit: no return. A ray starting in the wall: range 0.
    assert np.isinf(ranges[0])
    assert ranges[1] == 0.0


def test_rotated_map_origin():
    # The same map turned by 90 deg about the world origin: the wall face is now at world y = 0.9, and a
    # ray from (-0.25, 0.25) going +y travels 0.65 m to it (the grid's column axis points along world +y).
    grid = wall_map(origin=(0.0, 0.0, np.pi / 2))
    ranges = cast_rays(grid, np.array([[-0.25, 0.25]]), np.array([np.pi / 2]), max_range=12.0)
    np.testing.assert_allclose(ranges, [0.65], atol=1e-9)


def test_ray_from_outside_enters_the_map():
    # From x = -0.5 (outside, left of the map) towards +x: enters at x = 0, hits the face at 0.9: 1.4 m.
    ranges = cast_rays(wall_map(), np.array([[-0.5, 0.55]]), np.array([0.0]), max_range=12.0)
    np.testing.assert_allclose(ranges, [1.4], atol=1e-12)


def test_agrees_with_brute_force_marching_on_a_random_map():
    rng = np.random.default_rng(3)
    data = np.where(rng.random((60, 60)) < 0.04, 100, 0).astype(np.int8)
    data[25:35, 25:35] = 0  # a free patch for the ray origins
    grid = OccupancyGrid(data, 0.05, np.array([-1.0, -1.0, 0.0]))
    n = 400
    origins = rng.uniform(0.3, 0.7, (n, 2))  # world x, y in [0.3, 0.7): cells 26..33, free
    angles = rng.uniform(-np.pi, np.pi, n)
    exact = cast_rays(grid, origins, angles, max_range=5.0)
    # Brute force: sample each ray every 0.5 mm and take the first sample inside an occupied cell.
    step = 0.0005
    s = np.arange(1, int(5.0 / step)) * step
    pts = origins[:, None, :] + s[None, :, None] * np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
    rc = grid.world_to_cell(pts)
    inside = grid.contains(rc)
    rc = np.clip(rc, 0, 59)
    hit = inside & grid.occupied[rc[..., 0], rc[..., 1]]
    # A hit needs the ray still inside the map: after leaving it, nothing counts.
    left = np.cumsum(~inside, axis=1) > 0
    hit &= ~left
    first = np.where(hit.any(axis=1), s[np.argmax(hit, axis=1)], np.inf)
    finite = np.isfinite(first)
    assert finite.sum() > 300  # the test has teeth: most rays hit something
    assert not np.any(~np.isfinite(exact) & finite)
    # Sampling overshoots the exact border crossing by less than one step, except where the ray clips
    # the corner of an occupied cell over less than a step and the sampler steps over it (it then finds
    # a later cell, or none). There the exact hit point lies within a step of two cell borders at once.
    with np.errstate(invalid="ignore"):  # inf - inf where neither finds a hit
        diff = first - exact
    agree = (~np.isfinite(exact) & ~finite) | ((diff >= -1e-12) & (diff <= step + 1e-12))
    grazed = np.isfinite(exact) & ~agree
    end = origins[grazed] + exact[grazed, None] * np.stack([np.cos(angles[grazed]), np.sin(angles[grazed])], -1)
    offset = (end + 1.0) / 0.05  # cell units from the map origin
    assert np.all((np.abs(offset - np.round(offset)) * 0.05 < step).all(axis=1)), "a disagreement that is no graze"
    assert np.all(first[grazed] > exact[grazed])
    assert grazed.sum() <= 4


@pytest.mark.parametrize("angle", [0.0, np.pi / 2, np.pi, -np.pi / 2])
def test_axis_aligned_rays_have_no_division_trouble(angle):
    data = np.full((5, 5), 100, dtype=np.int8)
    data[1:4, 1:4] = 0
    grid = OccupancyGrid(data, 1.0, np.zeros(3))
    # From the centre (2.5, 2.5) of a free 3 x 3 block inside a 1-cell wall ring: 1.5 m in every axis direction.
    ranges = cast_rays(grid, np.array([[2.5, 2.5]]), np.array([angle]), max_range=10.0)
    np.testing.assert_allclose(ranges, [1.5], atol=1e-12)


def thick_wall_map(origin=(0.0, 0.0, 0.0)) -> OccupancyGrid:
    """10 x 10 cells of 0.1 m; columns 8-9 (x in [0.8, 1.0) in the grid frame) are a wall 2 cells thick."""
    data = np.zeros((10, 10), dtype=np.int8)
    data[:, 8:] = 100
    return OccupancyGrid(data, 0.1, np.array(origin))


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_surfaces_run_through_the_middle_of_the_boundary_cells(yaw):
    grid = thick_wall_map(origin=(0.0, 0.0, yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    origin = np.array([[0.25 * c - 0.25 * s, 0.25 * s + 0.25 * c]])  # (0.25, 0.25) in the grid frame
    angles = yaw + np.array([0.0, np.pi / 4])
    ranges = cast_rays(surfaces_through_cell_centres(grid), np.repeat(origin, 2, axis=0), angles, max_range=12.0)
    # The face of column 8 is at x = 0.8, the middle of its cells at x = 0.85: 0.6 m straight on, 0.6 sqrt(2) m at
    # 45 deg (reaching y = 0.85, inside the wall's rows). The map's own cells end the rays 0.05 m (0.05 sqrt 2) sooner.
    np.testing.assert_allclose(ranges, [0.6, 0.6 * np.sqrt(2.0)], atol=1e-9)
    np.testing.assert_allclose(
        cast_rays(grid, np.repeat(origin, 2, axis=0), angles, max_range=12.0), [0.55, 0.55 * np.sqrt(2.0)], atol=1e-9
    )


@pytest.mark.parametrize("layout", LAYOUTS)
def test_no_layout_has_a_feature_too_thin_for_its_surfaces(layout):
    # surfaces_through_cell_centres keeps a cell's middle where the 2 x 2 block of cells around a corner is occupied:
    # an occupied cell in no such block would vanish from the world the lidar sees while staying in the map.
    for seed in range(3):
        occupied = build_layout(layout, np.random.default_rng(seed)).grid.occupied
        blocks = occupied[:-1, :-1] & occupied[1:, :-1] & occupied[:-1, 1:] & occupied[1:, 1:]
        covered = np.zeros_like(occupied)
        for dr in (0, 1):
            for dc in (0, 1):
                covered[dr : dr + blocks.shape[0], dc : dc + blocks.shape[1]] |= blocks
        assert not np.any(occupied & ~covered), (layout, seed)

"""Branch-and-bound matcher: exact against brute force, candidates separated, scores and pyramid golden."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.geometry import wrap_angle
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.relocalization.bbs import BranchAndBoundMatcher, angular_step_for, subsample_scan
from prism_loc.relocalization.likelihood_pyramid import SCORE_MAX, block_max, likelihood_field
from prism_loc.relocalization.params import RelocalizationParams
from prism_loc.relocalization.search_tree import yaw_groups
from prism_loc.sim.raycast import cast_rays

RES = 0.05  # m / cell


def small_map() -> OccupancyGrid:
    """3 m x 3 m at 0.05 m: a walled square with three inner walls, origin off zero to exercise the frames."""
    data = np.zeros((60, 60), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[20:40, 25] = 100
    data[45, 5:20] = 100
    data[10:15, 40:50] = 100
    return OccupancyGrid(data, RES, np.array([-1.0, -0.5, 0.0]))


def scan_from(grid: OccupancyGrid, pose: np.ndarray, beams: int = 360, max_range: float = 10.0) -> np.ndarray:
    """(M, 2) exact endpoints in the base frame of a noiseless scan taken at `pose`."""
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    ranges = cast_rays(grid, np.tile(pose[:2], (beams, 1)), pose[2] + angles, max_range)
    ok = np.isfinite(ranges)
    return np.stack([ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])], axis=-1)


def brute_force_scores(grid: OccupancyGrid, params: RelocalizationParams, points: np.ndarray, yaws: np.ndarray):
    """(A, H, W) raw score of every pose of the finest grid (cell centres x yaws), -1 where no pose may stand.

    The definition the matcher documents, computed directly: point cell = floor((R p + r/2) / r) + (iy, ix).
    """
    field = likelihood_field(grid, params.bbs_likelihood_std).astype(np.int64)
    height, width = field.shape
    out = np.empty((len(yaws), height, width), dtype=np.int64)
    iy, ix = np.mgrid[0:height, 0:width]
    for a, yaw in enumerate(yaws):  # test-side brute force: one yaw at a time is clearer than fast
        c, s = math.cos(yaw), math.sin(yaw)
        cols = np.floor((c * points[:, 0] - s * points[:, 1] + 0.5 * RES) / RES).astype(np.int64)
        rows = np.floor((s * points[:, 0] + c * points[:, 1] + 0.5 * RES) / RES).astype(np.int64)
        r = iy[..., None] + rows
        q = ix[..., None] + cols
        inside = (r >= 0) & (r < height) & (q >= 0) & (q < width)
        out[a] = np.where(inside, field[np.clip(r, 0, height - 1), np.clip(q, 0, width - 1)], 0).sum(axis=-1)
    out[:, ~grid.free] = -1
    return out


def brute_force_candidates(scores: np.ndarray, yaws: np.ndarray, params: RelocalizationParams, full_raw: int):
    """Greedy separated local maxima over every leaf, the slow obvious way."""
    count, height, width = scores.shape
    padded = np.pad(scores, ((0, 0), (1, 1), (1, 1)), constant_values=-1)
    padded = np.concatenate([padded[-1:], padded, padded[:1]])  # yaw wraps around the full circle
    neighbour_max = np.full(scores.shape, -1, dtype=np.int64)
    for da in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if (da, dy, dx) != (0, 0, 0):
                    shifted = padded[1 + da : 1 + da + count, 1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width]
                    neighbour_max = np.maximum(neighbour_max, shifted)
    floor = math.ceil(params.bbs_min_score * full_raw)
    ia, iy, ix = np.nonzero((scores >= floor) & (scores >= neighbour_max))
    order = np.lexsort((ix, iy, ia, -scores[ia, iy, ix]))
    accepted: list[tuple[int, int, int, int]] = []
    for a, y, x in zip(ia[order], iy[order], ix[order], strict=True):
        score = int(scores[a, y, x])
        if accepted and score < params.bbs_min_score_ratio * accepted[0][3]:
            break
        same = [
            math.hypot(y - b[1], x - b[2]) * RES < params.bbs_separation_distance
            and abs(float(wrap_angle(yaws[a] - yaws[b[0]]))) < params.bbs_separation_angle
            for b in accepted
        ]
        if not any(same):
            accepted.append((int(a), int(y), int(x), score))
        if len(accepted) == params.bbs_top_k:
            break
    return accepted


EXACT_PARAMS = RelocalizationParams(
    bbs_depth=4,
    bbs_angular_step=0.05,
    bbs_max_points=60,
    bbs_min_score=0.3,
    bbs_min_score_ratio=0.0,
    bbs_top_k=4,
    bbs_separation_distance=0.5,
    bbs_separation_angle=0.5,
)


@pytest.mark.parametrize(
    ("angular_step", "yaw_count", "groups"),
    [
        # The scan reaches ~2.7 m = 54 cells: 0.05 rad moves it 2.7 cells per step, so only the root level
        # groups yaws (2 per node); at 0.0125 rad (0.7 cells per step) levels 2, 3 and 4 hold 2, 4 and 8.
        (0.05, 126, (1, 1, 1, 1, 2)),  # ceil(2 pi / 0.05) yaws
        (0.0125, 503, (1, 1, 2, 4, 8)),  # ceil(2 pi / 0.0125)
    ],
)
def test_best_pose_and_top_k_equal_brute_force_on_the_finest_grid(angular_step, yaw_count, groups):
    grid = small_map()
    points = scan_from(grid, np.array([0.3, 0.4, 0.7]))
    params = dataclasses.replace(EXACT_PARAMS, bbs_angular_step=angular_step)
    result = BranchAndBoundMatcher(params, grid).match(points)
    used = subsample_scan(points, params.bbs_scan_voxel, params.bbs_max_points)
    assert result.points_used == len(used) == 60
    reach_cells = np.hypot(used[:, 0], used[:, 1]).max() / RES
    assert yaw_groups(4, reach_cells * 2 * math.pi / yaw_count)[0] == groups
    yaws = np.arange(result.yaw_count) * (2 * math.pi / result.yaw_count)
    assert result.yaw_count == yaw_count
    brute = brute_force_scores(grid, params, used, yaws)
    full_raw = len(used) * SCORE_MAX
    # The maximum, to the last integer of the sums.
    assert round(result.scores[0] * full_raw) == brute.max()
    # Every candidate (the first is the maximum; ties go to the lowest yaw, row, column): same cells, same
    # order, same scores as the obvious greedy search over all leaves.
    expected = brute_force_candidates(brute, yaws, params, full_raw)
    assert len(expected) == params.bbs_top_k
    cells = np.array([[-1.0 + (x + 0.5) * RES, -0.5 + (y + 0.5) * RES, wrap_angle(yaws[a])] for a, y, x, _ in expected])
    np.testing.assert_allclose(result.poses[:, :2], cells[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(result.poses[:, 2] - cells[:, 2]), 0.0, atol=1e-9)
    np.testing.assert_array_equal(np.round(result.scores * full_raw), [e[3] for e in expected])
    # The search pruned: fewer nodes than half the leaves alone.
    assert result.nodes_evaluated < 0.5 * brute.size


def test_the_true_pose_is_found_within_one_grid_step():
    grid = small_map()
    truth = np.array([0.3, 0.4, 0.7])
    result = BranchAndBoundMatcher(EXACT_PARAMS, grid).match(scan_from(grid, truth))
    # Noiseless scan: the best pose is the grid pose nearest the truth, within half a cell and half a yaw step.
    assert np.abs(result.poses[0, :2] - truth[:2]).max() <= 0.5 * RES + 1e-9
    assert abs(wrap_angle(result.poses[0, 2] - truth[2])) <= 0.5 * result.angular_step + 1e-9


def test_window_search_equals_brute_force_inside_the_window():
    grid = small_map()
    points = scan_from(grid, np.array([0.3, 0.4, 0.7]))
    params = RelocalizationParams(bbs_depth=4, bbs_angular_step=0.05, bbs_max_points=60, bbs_min_score=0.0)
    center = np.array([0.52, 0.31, 0.9])  # off the cell grid: the window's poses are center + k * 0.05 m
    result = BranchAndBoundMatcher(params, grid).match(points, center, 0.3, 0.2, top_k=1)
    used = subsample_scan(points, params.bbs_scan_voxel, params.bbs_max_points)
    field = np.pad(likelihood_field(grid, params.bbs_likelihood_std).astype(np.int64), 60)  # off the map scores 0
    best = -1
    for k in range(-4, 5):  # yaw steps: ceil(0.2 / 0.05) = 4 each side
        yaw = 0.9 + k * 0.05
        c, s = math.cos(yaw), math.sin(yaw)
        for dy in range(-6, 7):  # floor(0.3 / 0.05) = 6 cells each side
            for dx in range(-6, 7):
                x0, y0 = center[0] - grid.origin[0] + dx * RES, center[1] - grid.origin[1] + dy * RES
                if not grid.free[int(math.floor(y0 / RES)), int(math.floor(x0 / RES))]:
                    continue
                cols = (
                    np.floor((c * used[:, 0] - s * used[:, 1] + (center[0] - grid.origin[0] - 6 * RES)) / RES).astype(
                        int
                    )
                    + dx
                    + 6
                )
                rows = (
                    np.floor((s * used[:, 0] + c * used[:, 1] + (center[1] - grid.origin[1] - 6 * RES)) / RES).astype(
                        int
                    )
                    + dy
                    + 6
                )
                best = max(best, int(field[rows + 60, cols + 60].sum()))
    assert round(result.scores[0] * len(used) * SCORE_MAX) == best
    assert np.abs(result.poses[0, :2] - center[:2]).max() <= 0.3 + 1e-9
    assert abs(result.poses[0, 2] - 0.9) <= 0.2 + 1e-9


def test_candidates_are_separated_above_the_floors_and_falling():
    grid = small_map()
    params = RelocalizationParams(
        bbs_depth=4,
        bbs_top_k=6,
        bbs_min_score=0.4,
        bbs_min_score_ratio=0.5,
        bbs_separation_distance=0.8,
        bbs_separation_angle=1.0,
    )
    result = BranchAndBoundMatcher(params, grid).match(scan_from(grid, np.array([-0.4, 1.6, -2.0])))
    assert 2 <= len(result.poses) <= 6
    assert np.all(np.diff(result.scores) <= 0)
    assert result.scores.min() >= max(0.4, 0.5 * result.scores[0]) - 1e-12
    for i in range(len(result.poses)):
        for j in range(i):
            far = np.hypot(*(result.poses[i, :2] - result.poses[j, :2])) >= 0.8
            turned = abs(wrap_angle(result.poses[i, 2] - result.poses[j, 2])) >= 1.0
            assert far or turned, (i, j)


def test_min_score_above_the_best_leaves_no_candidate_and_repeats_bit_identically():
    grid = small_map()
    points = scan_from(grid, np.array([0.3, 0.4, 0.7]))
    matcher = BranchAndBoundMatcher(RelocalizationParams(bbs_depth=4), grid)
    best = matcher.match(points).scores[0]
    none = matcher.match(points, min_score=min(1.0, best + 1e-3))
    assert none.poses.shape == (0, 3) and none.scores.shape == (0,)
    again_a, again_b = matcher.match(points), matcher.match(points)
    np.testing.assert_array_equal(again_a.poses, again_b.poses)
    np.testing.assert_array_equal(again_a.scores, again_b.scores)


def test_likelihood_field_and_pyramid_golden():
    data = np.zeros((5, 7), dtype=np.int8)
    data[2, 3] = 100
    field = likelihood_field(OccupancyGrid(data, 0.05, np.zeros(3)), std=0.1)
    assert field[2, 3] == SCORE_MAX == 255
    # Two cells (0.1 m) from the wall with std 0.1 m: exp(-0.5) * 255 = 154.67 -> 155.
    assert field[2, 5] == 155
    # Diagonal neighbour: d = 0.05 * sqrt(2), exp(-0.25) * 255 = 198.59 -> 199.
    assert field[1, 2] == 199
    values = np.random.default_rng(3).integers(0, 255, (13, 11)).astype(np.uint8)
    for size in (1, 2, 3, 4, 6, 8, 12):
        expected = np.array([[values[r : r + size, c : c + size].max() for c in range(11)] for r in range(13)])
        np.testing.assert_array_equal(block_max(values, size), expected)


def test_angular_step_follows_hess_eq_7_and_subsampling_is_one_point_per_voxel():
    # acos(1 - x) = sqrt(2x) (1 + x / 12 + ...); x = r^2 / (2 d^2) = 1.25e-5 for r = 0.05 m, d = 10 m:
    # 0.005 * (1 + 1.0417e-6) = 0.00500000520833 rad, a hair above r / d.
    points = np.array([[10.0, 0.0], [1.0, 1.0]])
    assert angular_step_for(points, 0.05) == pytest.approx(0.00500000520833, rel=1e-9)
    cloud = np.array([[0.01, 0.01], [0.02, 0.03], [0.12, 0.01], [np.nan, 1.0], [0.55, 0.5]])
    kept = subsample_scan(cloud, voxel=0.1, max_points=100)
    np.testing.assert_array_equal(kept, [[0.01, 0.01], [0.12, 0.01], [0.55, 0.5]])
    assert len(subsample_scan(np.random.default_rng(0).uniform(-5, 5, (1000, 2)), 0.0, 37)) == 37


def test_empty_map_or_scan_is_a_user_error():
    with pytest.raises(UserError, match="no occupied cell"):
        BranchAndBoundMatcher(RelocalizationParams(), OccupancyGrid(np.zeros((10, 10)), 0.05, np.zeros(3)))
    matcher = BranchAndBoundMatcher(RelocalizationParams(bbs_depth=4), small_map())
    with pytest.raises(UserError, match="scan: no finite point"):
        matcher.match(np.full((5, 2), np.nan))


def test_the_core_imports_no_gui():
    code = "import sys, prism_loc.relocalization; assert 'viser' not in sys.modules and 'app' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_numba_bounds_equal_the_numpy_reference():
    """bound_numba sums the same integers as the numpy gather: the same candidates, scores and node count, exactly.
    The 3 m map's whole-map search stays inside the padded frame, so the kernel (the fast path) is the one run."""
    from prism_loc.relocalization import search_tree

    if search_tree.numba_kernels() is None:
        pytest.skip("numba is not installed (the `fast` extra)")
    grid = small_map()
    points = scan_from(grid, np.array([0.3, 0.4, 0.7]))
    params = RelocalizationParams(bbs_depth=4, bbs_max_points=120, bbs_min_score=0.1)
    results = []
    for numba in (True, False):
        previous = search_tree.use_numba(numba)
        try:
            results.append(BranchAndBoundMatcher(params, grid).match(points, top_k=5))
        finally:
            search_tree.use_numba(previous)
    fast, reference = results
    assert len(reference.scores) >= 2  # several candidates: the later rounds of the search ran too
    np.testing.assert_array_equal(fast.poses, reference.poses)
    np.testing.assert_array_equal(fast.scores, reference.scores)
    assert fast.nodes_evaluated == reference.nodes_evaluated

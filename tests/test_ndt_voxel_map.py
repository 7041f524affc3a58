"""NdtVoxelMap: per-voxel statistics against numpy, the eigenvalue floor, min_points, 1- and 7-voxel lookups."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.maps.pcd import read_pcd
from prism_loc.ndt.dense_index import MARGIN, MAX_CELLS, DenseIndex
from prism_loc.ndt.voxel_hash import VoxelHash
from prism_loc.ndt.voxel_map import (
    KEY_FIELD_OFFSET,
    MAX_INDEX,
    NEIGHBOUR_OFFSETS,
    NdtVoxelMap,
    pack_indices,
    unpack_keys,
    voxel_keys,
)


def voxel_number(ndt_map: NdtVoxelMap, index: tuple[int, int, int]) -> int:
    hit = np.flatnonzero((ndt_map.indices == index).all(axis=1))
    assert len(hit) == 1, f"voxel {index} not in the map"
    return int(hit[0])


def blob(rng: np.random.Generator, corner, n: int, res: float = 1.0) -> np.ndarray:
    """n points uniform inside the voxel whose lower corner is `corner` (kept 1 mm off its faces)."""
    return np.asarray(corner, float) * res + rng.uniform(0.001, res - 0.001, (n, 3))


def test_mean_and_covariance_match_numpy():
    rng = np.random.default_rng(3)
    a, b = blob(rng, (0, 0, 0), 10), blob(rng, (2, 0, -1), 8)
    far = blob(rng, (100, 200, 300), 12) + 0.0  # far from the origin: the two-pass covariance keeps precision
    m = NdtVoxelMap.build(np.concatenate([a, b, far]), 1.0)
    assert len(m) == 3
    for pts, index in ((a, (0, 0, 0)), (b, (2, 0, -1)), (far, (100, 200, 300))):
        v = voxel_number(m, index)
        assert m.counts[v] == len(pts)
        np.testing.assert_allclose(m.means[v], pts.mean(axis=0), rtol=0, atol=1e-13)
        cov = np.cov(pts.T)  # unbiased, / (n - 1)
        # uniform blobs are far from flat: no eigenvalue is under 1 % of the largest, so nothing is floored
        assert m.raw_eigenvalues[v, 0] > 0.01 * m.raw_eigenvalues[v, 2]
        np.testing.assert_allclose(m.covariances[v], cov, rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.inverse_covariances[v], np.linalg.inv(cov), rtol=1e-10)
    np.testing.assert_allclose(m.centres[voxel_number(m, (2, 0, -1))], [2.5, 0.5, -0.5])


def test_planar_voxel_smallest_eigenvalue_raised_to_ratio_of_largest():
    rng = np.random.default_rng(4)
    gx, gy = np.meshgrid(np.linspace(0.1, 1.9, 7), np.linspace(0.1, 1.9, 7))
    # a square 7 x 7 grid at z = 0.5: raw eigenvalues (0, s, s) with s the variance of the 7 grid coordinates
    plane = np.c_[gx.ravel(), gy.ravel(), np.full(49, 0.5)] + rng.normal(0, 1e-9, (49, 3)) * [1, 1, 0]
    m = NdtVoxelMap.build(plane, 2.0, eigen_ratio=0.01)
    assert len(m) == 1
    raw, lam = m.raw_eigenvalues[0], m.eigenvalues[0]
    assert raw[0] == pytest.approx(0.0, abs=1e-15)
    assert lam[0] == pytest.approx(0.01 * raw[2], rel=1e-12)
    np.testing.assert_allclose(lam[1:], raw[1:], rtol=1e-12)  # above the floor: unchanged
    np.testing.assert_allclose(np.abs(m.normals[0]), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(m.covariances[0] @ m.inverse_covariances[0], np.eye(3), atol=1e-9)
    assert raw[2] == pytest.approx(np.var(np.linspace(0.1, 1.9, 7)) * 49 / 48, rel=1e-6)
    assert m.planarity[0] == pytest.approx(1.0, abs=1e-6)
    # the regularised covariance keeps the in-plane spread and gets a normal variance of 1 % of the largest
    np.testing.assert_allclose(m.covariances[0][:2, :2], np.cov(plane.T)[:2, :2], atol=1e-12)
    assert m.covariances[0][2, 2] == pytest.approx(0.01 * raw[2], rel=1e-12)


def test_line_voxel_two_eigenvalues_floored_and_ratio_is_a_parameter():
    line = np.c_[np.linspace(0.05, 0.95, 20), np.full(20, 0.3), np.full(20, 0.7)]
    m = NdtVoxelMap.build(line, 1.0, eigen_ratio=0.05)
    lam, raw = m.eigenvalues[0], m.raw_eigenvalues[0]
    np.testing.assert_allclose(lam, [0.05 * raw[2], 0.05 * raw[2], raw[2]], rtol=1e-12)
    assert raw[2] == pytest.approx(np.var(line[:, 0], ddof=1))
    assert m.planarity[0] == pytest.approx(0.0, abs=1e-12)  # a line is not a plane


def test_voxels_with_fewer_than_min_points_are_excluded():
    rng = np.random.default_rng(5)
    pts = np.concatenate([blob(rng, (0, 0, 0), 5), blob(rng, (1, 0, 0), 6), blob(rng, (0, 3, 0), 7)])
    assert sorted(map(tuple, NdtVoxelMap.build(pts, 1.0, min_points=6).indices)) == [(0, 3, 0), (1, 0, 0)]
    assert len(NdtVoxelMap.build(pts, 1.0, min_points=5)) == 3
    assert len(NdtVoxelMap.build(pts, 1.0, min_points=8)) == 0
    # 9 copies of one point have no shape (largest eigenvalue 0) and are dropped, as PCL drops singular voxels
    same = np.tile([[0.2, 0.2, 0.2]], (9, 1))
    assert len(NdtVoxelMap.build(np.concatenate([same, blob(rng, (1, 1, 1), 6)]), 1.0)) == 1


def test_one_and_seven_voxel_lookup_on_a_hand_built_grid():
    rng = np.random.default_rng(6)
    corners = [(0, 0, 0), (1, 0, 0), (0, 0, 1), (-1, -1, -1), (0, -1, 0)]
    m = NdtVoxelMap.build(np.concatenate([blob(rng, c, 6, 0.5) for c in corners]), 0.5)
    v = {c: voxel_number(m, c) for c in corners}
    queries = np.array(
        [
            [0.25, 0.25, 0.25],  # in (0, 0, 0)
            [0.75, 0.1, 0.4],  # in (1, 0, 0)
            [-0.01, -0.2, -0.49],  # in (-1, -1, -1): floor, not truncation, for negative coordinates
            [3.0, 3.0, 3.0],  # in no voxel, and none of its neighbours either
            [0.25, 0.25, -0.25],  # in (0, 0, -1), empty, whose +z neighbour is (0, 0, 0)
            [np.nan, 0.0, 0.0],  # not a point
            [1e12, 0.0, 0.0],  # beyond the key range: clamped, matches nothing
        ]
    )
    np.testing.assert_array_equal(
        m.lookup(queries, 1)[:, 0], [v[(0, 0, 0)], v[(1, 0, 0)], v[(-1, -1, -1)], -1, -1, -1, -1]
    )
    # 7: the containing voxel, then -x, +x, -y, +y, -z, +z
    expected = [
        [v[(0, 0, 0)], -1, v[(1, 0, 0)], v[(0, -1, 0)], -1, -1, v[(0, 0, 1)]],
        [v[(1, 0, 0)], v[(0, 0, 0)], -1, -1, -1, -1, -1],
        [v[(-1, -1, -1)], -1, -1, -1, -1, -1, -1],
        [-1] * 7,
        [-1, -1, -1, -1, -1, -1, v[(0, 0, 0)]],
        [-1] * 7,
        [-1] * 7,
    ]
    np.testing.assert_array_equal(m.lookup(queries, 7), expected)
    assert m.lookup(queries.reshape(7, 1, 3), 7).shape == (7, 1, 7)  # any leading shape
    with pytest.raises(ValueError, match="neighbours"):
        m.lookup(queries, 6)


def test_keys_round_trip_and_hash_agrees_with_searchsorted():
    rng = np.random.default_rng(7)
    idx = rng.integers(-MAX_INDEX, MAX_INDEX + 1, (5000, 3))
    keys = pack_indices(idx)
    np.testing.assert_array_equal(unpack_keys(keys), idx)
    stored = np.unique(keys)
    table = VoxelHash(stored)
    assert table.max_probe >= 1  # 5000 keys in 2^15 slots collide: the probing rounds are exercised
    queries = np.concatenate([rng.choice(stored, 20000), pack_indices(rng.integers(-MAX_INDEX, MAX_INDEX, (20000, 3)))])
    where = np.minimum(np.searchsorted(stored, queries), len(stored) - 1)
    expected = np.where(stored[where] == queries, where, len(stored))
    np.testing.assert_array_equal(table.lookup(queries), expected)
    m = NdtVoxelMap.build(rng.normal(0, 3, (20000, 3)), 0.5)
    q = voxel_keys(rng.normal(0, 3, (3000, 3)), 0.5)
    ref = m.lookup_keys(q)
    assert 0 < (ref >= 0).sum() < len(q)  # hits and misses
    np.testing.assert_array_equal(m.hash_index.lookup(q), np.where(ref >= 0, ref, len(m)))


def test_dense_index_agrees_with_the_lookup_inside_outside_and_far_from_the_map():
    rng = np.random.default_rng(9)
    m = NdtVoxelMap.build(rng.normal(0, 3, (20000, 3)), 0.5)
    dense = m.dense_index
    extent = np.ptp(m.indices, axis=0) + 1
    assert dense.shape == tuple(extent + 2 * MARGIN) and dense.missing == len(m)
    # near the map (hits and misses), in its margin, and far beyond it (clamped onto the margin)
    pts = np.concatenate([rng.normal(0, 3, (3000, 3)), rng.normal(0, 9, (3000, 3)), rng.normal(0, 1e4, (100, 3))])
    units = pts / m.resolution + KEY_FIELD_OFFSET  # the kernel's coordinates: voxel units, offset
    for neighbours in (1, 7):
        expected = m.lookup(pts, neighbours)
        assert 0 < (expected >= 0).sum() < expected.size
        got = dense.cells[
            dense.linear(_clamped_cell(dense, units))[:, None] + dense.deltas(NEIGHBOUR_OFFSETS[neighbours])
        ]
        np.testing.assert_array_equal(got, np.where(expected >= 0, expected, len(m)))
    np.testing.assert_array_equal(dense.lookup(units), np.where(m.lookup(pts)[:, 0] >= 0, m.lookup(pts)[:, 0], len(m)))


def _clamped_cell(dense: DenseIndex, units: np.ndarray) -> np.ndarray:
    return np.minimum(np.maximum(units, dense.low), dense.high).astype(np.int64) - dense.origin


def test_dense_index_only_for_boxes_up_to_max_cells():
    side = int(round(MAX_CELLS ** (1 / 3)))  # a cube of this many voxels a side, margins included, is ~MAX_CELLS
    corners = np.array([[0, 0, 0], [side, side, side]])
    assert DenseIndex.build(corners, KEY_FIELD_OFFSET) is None  # (side + 7)^3 > MAX_CELLS
    small = DenseIndex.build(corners // 4, KEY_FIELD_OFFSET)
    assert small is not None and small.cells.size <= MAX_CELLS
    assert DenseIndex.build(np.zeros((0, 3), dtype=np.int64), KEY_FIELD_OFFSET) is None


def test_build_is_deterministic_and_order_independent():
    rng = np.random.default_rng(8)
    pts = rng.normal(0, 4, (30000, 3))
    a, b = NdtVoxelMap.build(pts, 1.0), NdtVoxelMap.build(pts.copy(), 1.0)
    for name in ("keys", "counts", "means", "covariances", "inverse_covariances", "eigenvalues"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = NdtVoxelMap.build(pts[rng.permutation(len(pts))], 1.0)
    np.testing.assert_array_equal(a.keys, c.keys)
    np.testing.assert_array_equal(a.counts, c.counts)
    np.testing.assert_allclose(a.means, c.means, atol=1e-12)
    np.testing.assert_allclose(a.covariances, c.covariances, atol=1e-12)


def test_bad_input_is_rejected_with_a_reason():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        NdtVoxelMap.build(np.zeros((5, 2)), 1.0)
    with pytest.raises(ValueError, match="finite"):
        NdtVoxelMap.build(np.array([[0.0, np.nan, 0.0]] * 6), 1.0)
    with pytest.raises(ValueError, match="resolution"):
        NdtVoxelMap.build(np.zeros((6, 3)), 0.0)
    with pytest.raises(ValueError, match="voxels from the origin"):
        NdtVoxelMap.build(np.array([[2e6, 0.0, 0.0]] * 6), 1.0)
    with pytest.raises(ValueError, match="eigen_ratio"):
        NdtVoxelMap.build(np.zeros((6, 3)), 1.0, eigen_ratio=0.0)


def test_real_map_voxels(shared_data):
    xyz = read_pcd(shared_data / "hdl-501-map" / "hdl_501_filtered_map.pcd").xyz.astype(np.float64)
    m = NdtVoxelMap.build(xyz, 1.0)
    assert len(xyz) == 62863
    # 321 occupied 1 m voxels (np.unique of floor(p)), of which those with >= 6 points keep a distribution
    occupied, counts = np.unique(np.floor(xyz), axis=0, return_counts=True)
    assert len(occupied) == 321 and len(m) <= int((counts >= 6).sum())
    assert m.counts.min() >= 6 and m.counts.sum() <= len(xyz)
    assert (m.eigenvalues[:, 0] >= 0.01 * m.eigenvalues[:, 2] * (1 - 1e-12)).all()
    np.testing.assert_allclose(
        m.covariances @ m.inverse_covariances, np.broadcast_to(np.eye(3), (len(m), 3, 3)), atol=1e-8
    )
    v = int(np.argmax(m.counts))
    inside = (np.floor(xyz) == m.indices[v]).all(axis=1)
    np.testing.assert_allclose(m.means[v], xyz[inside].mean(axis=0), atol=1e-9)
    assert m.lookup(xyz[inside][:10], 1)[:, 0].tolist() == [v] * 10

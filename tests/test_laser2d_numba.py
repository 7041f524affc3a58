"""The numba kernels of the likelihood-field models against the numpy reference (likelihood_field.use_numba)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from prism_loc.geometry import compose
from prism_loc.laser2d import likelihood_field
from prism_loc.laser2d.likelihood_field import LikelihoodFieldModel, LikelihoodFieldProbModel, use_numba
from prism_loc.laser2d.scan import ScanBeams
from prism_loc.maps.occupancy import OccupancyGrid


@pytest.fixture
def numba_kernels():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    if likelihood_field._complex64_multiply_is_fused() is None:
        pytest.skip("this numpy rounds complex64 products in neither known way; the numpy path runs")
    previous = use_numba(True)
    yield likelihood_field.numba_kernels()
    use_numba(previous)


def _world(seed: int):
    """A random map with a rotated origin, poses over it and a 1 m margin around it (so some endpoints fall off the
    map), and a scan whose beams reach up to 4 m."""
    rng = np.random.default_rng(seed)
    h, w = rng.integers(20, 80, 2)
    data = np.where(rng.random((h, w)) < 0.05, 100, 0).astype(np.int8)
    res = float(rng.choice([0.05, 0.1]))
    origin = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi)])
    grid = OccupancyGrid(data, res, origin)
    n = 3000
    local = np.column_stack([rng.uniform(-1.0, w * res + 1.0, n), rng.uniform(-1.0, h * res + 1.0, n)])
    c, s = np.cos(origin[2]), np.sin(origin[2])
    xy = origin[:2] + local @ np.array([[c, s], [-s, c]])
    poses = np.column_stack([xy, rng.uniform(-4.0, 4.0, n)])  # yaw unwrapped on purpose
    b = int(rng.integers(2, 100))
    scan = ScanBeams(rng.uniform(0.05, 4.0, b), rng.uniform(-np.pi, np.pi, b), 8.0, 0.0, b, 0)
    return grid, poses, scan


def _both(model, poses, scan, converged=False):
    use_numba(False)
    reference = model.log_likelihood(poses, scan, converged)
    skipped_numpy = getattr(model, "last_skipped_beams", None)
    use_numba(True)
    fused = model.log_likelihood(poses, scan, converged)
    assert getattr(model, "last_skipped_beams", None) == skipped_numpy
    return reference, fused


@pytest.mark.parametrize("seed", range(6))
def test_numba_and_numpy_agree_on_random_maps_poses_and_scans(numba_kernels, seed):
    assert numba_kernels is not None
    grid, poses, scan = _world(seed)
    models = [
        LikelihoodFieldModel(grid, 0.5, 0.5, 0.2, 1.0),
        LikelihoodFieldProbModel(grid, 0.95, 0.05, 0.2, 2.0),
        LikelihoodFieldProbModel(grid, 0.7, 0.3, 0.1, 1.0, importance_factor=0.3),
    ]
    for model in models:
        reference, fused = _both(model, poses, scan)
        # Same cells, same float32 table values; only the float64 sum over beams runs in another order.
        np.testing.assert_allclose(fused, reference, rtol=1e-9, atol=1e-12)


def test_numba_puts_every_endpoint_in_numpy_s_cell(numba_kernels):
    # A table holding each cell's own index (exact in float64) and one beam per call: the kernel's sum is the cell.
    grid, poses, scan = _world(11)
    poses = np.tile(poses, (30, 1)) + np.random.default_rng(1).normal(0.0, 0.3, (30 * len(poses), 3))  # 90,000
    model = LikelihoodFieldModel(grid, 0.5, 0.5, 0.2, 1.0)
    offsets = model.indexer.beam_offsets(scan)
    cells = np.arange(np.prod(model.indexer.padded_shape), dtype=np.float64)
    for k in range(len(offsets)):
        args = model._kernel_args(poses, offsets[k : k + 1])
        got = numba_kernels.endpoint_sums(*args, cells, *model._kernel_grid())
        np.testing.assert_array_equal(got, model.indexer.flat_indices(poses, offsets[k : k + 1])[:, 0])


@pytest.mark.parametrize("count", [1, 3, 4, 5, 7, 10])
def test_numba_sums_each_particle_as_if_it_were_alone(numba_kernels, count):
    # endpoint_sums adds numba_kernels.LANES particles side by side and the remainder one by one: every particle's
    # sum must be the same bits as a call with that particle alone, whatever its place and the count.
    grid, poses, scan = _world(13)
    model = LikelihoodFieldProbModel(grid, 0.95, 0.05, 0.2, 2.0)
    offsets, table = model.indexer.beam_offsets(scan), model._table(scan.range_max)
    together = numba_kernels.endpoint_sums(*model._kernel_args(poses[:count], offsets), table, *model._kernel_grid())
    for j in range(count):
        alone = numba_kernels.endpoint_sums(
            *model._kernel_args(poses[j : j + 1], offsets), table, *model._kernel_grid()
        )
        assert together[j].tobytes() == alone[0].tobytes()
    np.testing.assert_allclose(together, _both(model, poses[:count], scan)[0], rtol=1e-9, atol=1e-12)


def test_numba_puts_every_pose_where_numpy_does(numba_kernels):
    # The float32 position and heading in cell units, bit for bit, for poses with yaws far outside [-pi, pi).
    grid, poses, _ = _world(12)
    poses[:, 2] *= 25.0
    model = LikelihoodFieldModel(grid, 0.5, 0.5, 0.2, 1.0)
    g = compose(model.indexer._grid_from_map, poses)
    position = ((g[:, 0] * model.indexer._inv_res + 1.0) + 1j * (g[:, 1] * model.indexer._inv_res + 1.0)).astype(
        np.complex64
    )
    heading = np.exp(1j * g[:, 2]).astype(np.complex64)
    got = numba_kernels.cell_poses(poses, model._kernel_frame())
    for a, b in zip(got, (position.real, position.imag, heading.real, heading.imag), strict=True):
        np.testing.assert_array_equal(a, b)


def test_beam_skipping_counts_and_keeps_the_same_beams(numba_kernels):
    rng = np.random.default_rng(3)
    data = np.zeros((60, 60), dtype=np.int8)
    data[[5, -5], :] = 100
    data[:, [5, -5]] = 100
    grid = OccupancyGrid(data, 0.05, np.zeros(3))
    poses = np.column_stack([rng.normal(1.5, 0.05, 500), rng.normal(1.5, 0.05, 500), rng.normal(0.0, 0.05, 500)])
    bearings = np.linspace(-np.pi, np.pi, 40, endpoint=False)
    # The box's walls are 1.25 m from its centre; every fourth beam is 0.6 m too long (off the wall: disagrees).
    ranges = np.full(40, 1.25) / np.maximum(np.abs(np.cos(bearings)), np.abs(np.sin(bearings)))
    ranges[::4] += 0.6
    scan = ScanBeams(ranges, bearings, 8.0, 0.0, 40, 0)
    model = LikelihoodFieldProbModel(grid, 0.95, 0.05, 0.2, 2.0, do_beamskip=True, beam_skip_distance=0.3)
    reference, fused = _both(model, poses, scan, converged=True)
    assert model.last_skipped_beams >= 10  # the long beams at least
    np.testing.assert_allclose(fused, reference, rtol=1e-9, atol=1e-12)


def test_numba_runs_are_identical_bytes(numba_kernels):
    grid, poses, scan = _world(5)
    model = LikelihoodFieldProbModel(grid, 0.95, 0.05, 0.2, 2.0)
    first = model.log_likelihood(poses, scan)
    assert all(model.log_likelihood(poses, scan).tobytes() == first.tobytes() for _ in range(5))


def test_use_numba_false_runs_numpy_and_returns_the_previous_setting(monkeypatch):
    previous = use_numba(False)
    try:
        assert likelihood_field.numba_kernels() is None
        assert use_numba(False) is False
    finally:
        use_numba(previous)


def test_numba_is_imported_on_the_first_update_not_with_the_session():
    code = "import sys, prism_loc.replay.session, prism_loc.laser2d; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_kld_hash_counts_the_same_bins_as_the_sort():
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.mcl.kld import (
        BIN_SIZE_XY,
        BIN_SIZE_YAW,
        YAW_BINS,
        _kernels,
        bin_coordinates_numpy,
        occupied_bins_numpy,
    )

    rng = np.random.default_rng(4)
    kernels = _kernels()
    assert kernels is not None
    for m, spread in [(1, 3), (17, 2), (5000, 40), (20000, 1 << 40)]:
        keys = rng.integers(-spread, spread, m)  # negative keys and many repeats
        np.testing.assert_array_equal(kernels.occupied_bins(keys), occupied_bins_numpy(keys))
    # Bins of poses anywhere, yaws unwrapped by many turns, and exactly on bin edges.
    poses = np.column_stack(
        [rng.uniform(-1e3, 1e3, 100_000), rng.uniform(-5, 5, 100_000), rng.uniform(-60, 60, 100_000)]
    )
    poses[:1000, 0] = rng.integers(-100, 100, 1000) * BIN_SIZE_XY
    poses[1000:2000, 2] = rng.integers(-400, 400, 1000) * BIN_SIZE_YAW
    got = kernels.bin_coordinates(poses, BIN_SIZE_XY, BIN_SIZE_YAW, YAW_BINS)
    np.testing.assert_array_equal(got, bin_coordinates_numpy(poses))


def test_the_kernels_wrap_angles_as_geometry_does_bit_for_bit():
    numba = pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    from prism_loc.geometry import wrap_angle
    from prism_loc.mcl import kld_numba

    @numba.njit
    def wrap_all(angles):
        out = np.empty_like(angles)
        for i in range(len(angles)):
            out[i] = kld_numba.wrap_angle(angles[i])
        return out

    rng = np.random.default_rng(8)
    # Many turns either way, exact multiples of pi (the bin edges of the shifted angle) and signed zeros.
    angles = np.concatenate([rng.uniform(-60, 60, 200_000), rng.integers(-50, 50, 1000) * np.pi, [0.0, -0.0, np.pi]])
    np.testing.assert_array_equal(wrap_all(angles).view(np.int64), wrap_angle(angles).view(np.int64))

"""The per-scan kernels of laser2d's pipeline against their numpy references, byte for byte (issue 22): the
endpoints outside the map (`map_checks_numba`), the deskewing pass (`deskew_numba`), and TF's one-edge float path
of `lookup_pose2d` against the general lookup."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.laser2d import deskew, map_checks, scan
from prism_loc.laser2d.scan import ScanBeams, select_beams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan, Transform
from prism_loc.tf_buffer import ExtrapolationError, TfBuffer


def _kernels_present(module) -> None:
    pytest.importorskip("numba", reason="numba (a default dependency) does not import here: only numpy runs")
    assert module._switch.kernels() is not None


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0])
def test_outside_fraction_counts_the_references_points(yaw):
    _kernels_present(map_checks)
    grid = OccupancyGrid(np.zeros((40, 60), dtype=np.int8), 0.05, np.array([-1.0, 0.5, yaw]))
    rng = np.random.default_rng(3)
    points = rng.uniform(-4.0, 4.0, (2000, 2))
    # on the cell edges and corners: x = origin + k * resolution rotated, where floor decides in or out
    c, s = np.cos(yaw), np.sin(yaw)
    edges = np.array([[u, v] for u in (0.0, 3.0, -1e-12) for v in (0.0, 2.0, 2.0 - 1e-12)])
    points[: len(edges)] = grid.origin[:2] + edges @ np.array([[c, s], [-s, c]])
    points[10:14] = [[np.nan, 0.0], [0.0, np.inf], [-np.inf, 1.0], [1e300, -1e300]]
    for chunk in (points, points[:7], points[10:14], points[::5]):
        with np.errstate(invalid="ignore"):  # numpy casts NaN and inf cells to INT64_MIN: outside
            reference = map_checks.outside_fraction_numpy(grid, chunk)
        got = map_checks.outside_fraction(grid, np.ascontiguousarray(chunk))
        assert got == reference and type(got) is float
    assert 0.3 < map_checks.outside_fraction(grid, points) < 1.0  # a mix, not all in or out
    assert map_checks.outside_fraction(grid, points[10:14]) == 1.0


def test_deskew_kernel_gives_the_references_bytes():
    _kernels_present(deskew)
    rng = np.random.default_rng(7)
    n = 240
    indices = np.sort(rng.choice(720, n, replace=False))
    beams = ScanBeams(
        ranges=rng.uniform(0.1, 12.0, n),
        bearings=-np.pi + indices * (2 * np.pi / 720),
        range_max=12.0,
        range_min=0.1,
        valid_count=n,
        skipped_invalid=720 - n,
        indices=indices,
    )
    for mount in ([0.1, 0.0, 0.0], [0.2, -0.05, np.pi], [-0.3, 0.1, 2.5]):
        for velocity in ([0.5, 0.0, 0.4], [-1.0, 0.2, -2.0], [0.0, 0.0, 1e-9]):
            got = deskew.deskew_beams(beams, np.array(mount), np.array(velocity), 1e-4)
            ref = deskew.deskew_beams_numpy(beams, np.array(mount), np.array(velocity), 1e-4)
            assert got.ranges.tobytes() == ref.ranges.tobytes() and got.bearings.tobytes() == ref.bearings.tobytes()
            assert not np.array_equal(got.bearings, beams.bearings)  # it did move them
    assert deskew.deskew_beams(beams, np.zeros(3), np.zeros(3), 1e-4) is beams  # no motion: untouched
    assert deskew.deskew_beams(beams, np.zeros(3), np.array([np.nan, 0.0, 0.0]), 1e-4) is not beams  # NaN: moves
    previous = deskew._switch.use(False)
    try:
        ref = deskew.deskew_beams(beams, np.array([0.1, 0.0, 0.3]), np.array([0.5, 0.0, 0.4]), 1e-4)
    finally:
        deskew._switch.use(previous)
    got = deskew.deskew_beams(beams, np.array([0.1, 0.0, 0.3]), np.array([0.5, 0.0, 0.4]), 1e-4)
    assert got.ranges.tobytes() == ref.ranges.tobytes()


def _selections(laser_scan: LaserScan) -> list[ScanBeams]:
    return [
        select_beams(laser_scan, wanted, low, high, keep)
        for wanted in (2, 3, 60, 240, 5000)
        for low, high in ((-1.0, -1.0), (0.5, 8.0))
        for keep in (False, True)
    ]


def test_select_beams_kernel_gives_the_references_beams():
    _kernels_present(scan)
    rng = np.random.default_rng(5)
    ranges = rng.uniform(0.0, 14.0, 720).astype(np.float32)
    ranges[rng.choice(720, 150, replace=False)] = np.nan
    ranges[:6] = [np.inf, -np.inf, 12.0, 0.12, 0.0, np.float32(12.0) - np.float32(1e-6)]  # on and around the limits
    for dtype in (np.float32, np.float64):
        laser_scan = LaserScan(1.0, "laser", -3.1, 3.1, 6.2 / 719, 1e-4, 0.1, 0.12, 12.0, ranges.astype(dtype), ranges)
        got = _selections(laser_scan)
        previous = scan._switch.use(False)
        try:
            expected = _selections(laser_scan)
        finally:
            scan._switch.use(previous)
        for a, b in zip(got, expected, strict=True):
            assert a.indices.dtype == b.indices.dtype == np.int64 and np.array_equal(a.indices, b.indices)
            assert a.ranges.tobytes() == b.ranges.tobytes() and a.bearings.tobytes() == b.bearings.tobytes()
            assert (a.valid_count, a.skipped_invalid, a.range_min, a.range_max) == (
                b.valid_count,
                b.skipped_invalid,
                b.range_min,
                b.range_max,
            )
    assert [len(b.indices) for b in got[:4]] == [2, 2, 2, 2] and got[-1].valid_count < 720
    all_nan = LaserScan(
        1.0, "laser", -3.1, 3.1, 6.2 / 719, 1e-4, 0.1, 0.12, 12.0, np.full(720, np.nan, np.float32), ranges
    )
    assert len(select_beams(all_nan, 60, -1.0, -1.0).indices) == 0


def _odom_buffer() -> TfBuffer:
    tf = TfBuffer()
    rng = np.random.default_rng(11)
    for k in range(50):
        yaw = 0.3 * k + rng.normal(0.0, 0.01)
        q = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]) * (1.0 + 1e-9 * k)
        tf.add(Transform(100.0 + 0.05 * k, "odom", "base_link", rng.normal(0.0, 5.0, 3), q))
    tf.add(Transform(0.0, "base_link", "laser", np.array([0.1, 0.0, 0.2]), np.array([0.0, 0.0, 0.0, 1.0])), True)
    return tf


def test_one_edge_lookup_pose2d_gives_the_general_lookups_bytes():
    from prism_loc.geometry import yaw_from_quaternion

    tf = _odom_buffer()
    for stamp in (100.0, 100.0125, 101.3, 102.45, 102.45 + 0.05, 99.99):
        got = tf.lookup_pose2d("odom", "base_link", stamp, 0.1)
        t, q = tf.lookup("odom", "base_link", np.array(stamp), 0.1)  # a 0-d array: not the float path
        expected = np.array([t[0], t[1], yaw_from_quaternion(q)])
        assert got.shape == (3,) and got.tobytes() == expected.tobytes(), stamp
    # the chains the float path leaves to lookup answer as before
    assert tf.lookup_pose2d("odom", "laser", 101.0, 0.1).shape == (3,)
    assert tf.lookup_pose2d("base_link", "odom", 101.0, 0.1).shape == (3,)
    with pytest.raises(ExtrapolationError, match="odom -> base_link: stamp 110.000000 s"):
        tf.lookup_pose2d("odom", "base_link", 110.0, 0.1)
    assert np.isnan(tf.lookup_pose2d("odom", "base_link", float("nan"), 0.1)).all()

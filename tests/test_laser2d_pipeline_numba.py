"""The per-scan kernels of laser2d's pipeline against their numpy references, byte for byte (issue 22): the
endpoints outside the map (`map_checks_numba`), the deskewing pass (`deskew_numba`), and TF's one-edge float path
of `lookup_pose2d` against the general lookup."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.laser2d import deskew, map_checks
from prism_loc.laser2d.scan import ScanBeams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import Transform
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

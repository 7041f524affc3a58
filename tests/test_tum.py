"""TUM files: exact round trip of 1.7e9-s stamps, the yaw-only quaternion, and errors naming the line."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.evaluation.tum import format_tum, read_tum, write_tum


def test_round_trip_keeps_every_bit_of_epoch_stamps(tmp_path):
    rng = np.random.default_rng(3)
    # Stamps near 1.7e9 s with ns fractions: float64 spacing there is 2.4e-7 s, so %.9f must read back exactly.
    stamps = 1.7e9 + np.sort(rng.uniform(0.0, 60.0, 50))
    poses = np.column_stack([rng.uniform(-10, 10, 50), rng.uniform(-10, 10, 50), rng.uniform(-np.pi, np.pi, 50)])
    path = write_tum(tmp_path / "t.tum", stamps, poses)
    back = read_tum(path)
    np.testing.assert_array_equal(back.stamps, stamps)
    np.testing.assert_allclose(back.poses2d, poses, atol=1e-8)  # 9 printed decimals
    assert np.all(back.positions[:, 2] == 0.0)


def test_line_is_t_x_y_z_then_quaternion_w_last():
    # yaw pi/2: q = (0, 0, sin(pi/4), cos(pi/4)) = (0, 0, 0.707106781, 0.707106781)
    # The float64 nearest to 1700000000.123456789 is 1700000000.123456716537..., printed to 9 decimals.
    text = format_tum(np.array([1700000000.123456789]), np.array([[1.5, -2.0, np.pi / 2]]))
    assert (
        text
        == "1700000000.123456717 1.500000000 -2.000000000 0.000000000 0.000000000 0.000000000 0.707106781 0.707106781\n"
    )


def test_comments_and_blank_lines_are_skipped(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("# t x y z qx qy qz qw\n\n1.0 2 3 0 0 0 0 1\n")
    back = read_tum(path)
    assert back.stamps.tolist() == [1.0]
    assert back.poses2d.tolist() == [[2.0, 3.0, 0.0]]


def test_malformed_line_names_file_and_line(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("1 2 3 0 0 0 0 1\n1 2 3\n")
    with pytest.raises(UserError, match=r"bad\.tum:2: expected 8 numbers .* got 3"):
        read_tum(path)
    path.write_text("1 2 3 0 0 0 zero 1\n")
    with pytest.raises(UserError, match=r"bad\.tum:1: expected 8 numbers"):
        read_tum(path)
    with pytest.raises(UserError, match="not found"):
        read_tum(tmp_path / "missing.tum")

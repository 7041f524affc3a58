"""What the real logs have and simulate2d lacked (issue 18): slip on in-place turns, late scan stamps, invalid
returns written as 0.0. Each is off by default, draws from its own stream, and changes only what it names."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from sim_fixtures import make_sim_world

from app.commands import simulate2d as command
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.sim.lidar import LidarModel, noisy_ranges
from prism_loc.sim.odometry import IN_PLACE_SPEED, OdometryNoise, TurnSlip, simulate_odometry
from prism_loc.sim.simulate import simulate2d

TURN_SLIP = 0.2  # each in-place turn over-counted by 10-20 %


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """The plain 12 s sample-like world and the same world with all three options (12 s: the first in-place turn)."""
    plain = make_sim_world(tmp_path_factory, duration=12.0)
    real = simulate2d(
        tmp_path_factory.mktemp("real_robot"),
        seed=0,
        duration=12.0,
        turn_slip=TURN_SLIP,
        scan_lag=0.3,
        lidar=LidarModel(invalid_as_zero=True),
    )
    return plain, real


def test_turn_slip_overcounts_each_in_place_turn_by_its_own_fraction():
    # A robot that turns 1 rad in place, drives 1 m, turns -1 rad: two turns, two draws, none on the drive.
    step = 0.01
    yaw = np.concatenate([np.linspace(0.0, 1.0, 101), np.ones(100), np.linspace(1.0, 0.0, 101)[1:]])
    x = np.concatenate([np.zeros(101), np.linspace(0.0, 1.0, 101)[1:], np.ones(100)])
    truth = np.stack([x * np.cos(1.0), x * np.sin(1.0), yaw], axis=-1)
    silent = simulate_odometry(truth, step, np.random.default_rng(0), _silent())
    slipped = simulate_odometry(truth, step, np.random.default_rng(0), _silent(), None, TurnSlip((0.1, 0.2)),
                                np.random.default_rng(1))  # fmt: skip
    extra = np.diff(slipped.pose[:, 2]) - np.diff(silent.pose[:, 2])
    first, second = extra[:100].sum(), extra[200:].sum()
    draws = np.random.default_rng(1).uniform(0.1, 0.2, size=2)  # the same stream: one draw per turn, in order
    np.testing.assert_allclose([first, second], [1.0 * draws[0], -1.0 * draws[1]], atol=1e-12)
    assert np.all(extra[100:200] == 0.0)  # the straight drive is not a turn in place


def test_the_options_change_only_what_they_name(worlds):
    plain, real = worlds
    np.testing.assert_array_equal(real.drive.pose, plain.drive.pose)  # the same building and drive
    assert real.grid.data.tobytes() == plain.grid.data.tobytes()
    # Late stamps: every scan stamped 0.3 s after the time its first beam was cast.
    np.testing.assert_allclose(real.scan_stamps - plain.scan_stamps, 0.3, atol=1e-6)
    # Turn slip: the odometry's yaw differs from the plain world's only while turning in place.
    yaw_gap = np.abs(real.odometry.pose[:, 2] - plain.odometry.pose[:, 2])
    step = real.drive.t[1] - real.drive.t[0]
    speed = np.hypot(*np.diff(real.drive.pose[:, :2], axis=0).T) / step
    turning = (np.abs(np.diff(real.drive.pose[:, 2])) > 0.0) & (speed < IN_PLACE_SPEED)
    assert turning.any()
    start = np.flatnonzero(turning)[0]
    end = start + np.argmin(turning[start:])  # the first in-place turn is steps start .. end - 1
    assert yaw_gap[: start + 1].max() == 0.0
    # The same odometry stream draws the same random walks, so the turn adds exactly f times its angle, f in
    # [TURN_SLIP / 2, TURN_SLIP].
    angle = abs(real.drive.pose[end, 2] - real.drive.pose[start, 2])
    assert angle > 0.5
    assert TURN_SLIP / 2 * angle - 1e-9 <= yaw_gap[end] <= TURN_SLIP * angle + 1e-9
    summary = real.summary()
    assert "in-place turns over-counted by up to 20%" in summary and "scans stamped 0.3 s late" in summary


def test_invalid_returns_are_written_as_zero(worlds):
    plain, real = worlds
    a = np.stack([m.msg.ranges for m in open_log(plain.log_path).messages(["/scan"])])
    b = np.stack([m.msg.ranges for m in open_log(real.log_path).messages(["/scan"])])
    invalid = ~np.isfinite(a)
    assert invalid.sum() > 100  # +inf beyond 12 m and 0.2 % NaN
    assert np.all(np.isfinite(b)) and np.all(b[invalid] == 0.0)
    np.testing.assert_array_equal(b[~invalid], a[~invalid])  # the same lidar stream otherwise


def test_zero_invalid_keeps_every_valid_range():
    exact = np.array([[1.0, np.inf, 5.0, 20.0]])
    model = LidarModel(range_noise_std=0.0, short_rate=0.0, nan_rate=0.0, invalid_as_zero=True)
    np.testing.assert_array_equal(noisy_ranges(exact, model, np.random.default_rng(0)), [[1.0, 0.0, 5.0, 0.0]])


@pytest.mark.parametrize(
    "kwargs, message",
    [({"turn_slip": 1.5}, "turn_slip: expected a fraction 0 to 1"), ({"scan_lag": -0.1}, "scan_lag: expected 0 to 1")],
)
def test_bad_real_robot_options_are_user_errors(tmp_path, kwargs, message):
    with pytest.raises(UserError, match=message):
        simulate2d(tmp_path, duration=2.0, **kwargs)


def test_command_line_options(tmp_path, capsys):
    argv = ["--out", str(tmp_path / "w"), "--duration", "2", "--turn-slip", "0.1", "--scan-lag", "0.05"]
    parser = _parser()
    assert command.run(parser.parse_args([*argv, "--zero-invalid"])) == 0
    printed = capsys.readouterr().out
    assert "over-counted by up to 10%" in printed and "0.05 s late" in printed and "written as 0.0" in printed


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser


def _silent() -> OdometryNoise:
    return OdometryNoise((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0, 0.0, 0.0)

"""Drifting wheel odometry: exact without noise, zero while standing, drift as the model says."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from sim_fixtures import sim_world  # noqa: F401

from prism_loc.geometry import between, compose, wrap_angle
from prism_loc.sim.odometry import OdometryNoise, simulate_odometry

SILENT = OdometryNoise(
    translation_scale_error=(0.0, 0.0),
    heading_drift_deg_per_m=(0.0, 0.0),
    rotation_scale_error=(0.0, 0.0),
    translation_walk_std=0.0,
    heading_walk_std_deg=0.0,
    rotation_walk_std_deg=0.0,
)


def straight_line(length: float, steps: int) -> np.ndarray:
    """(steps + 1, 3) poses along +x from (1, 2, 0): the robot drives `length` m without turning."""
    x = 1.0 + np.linspace(0.0, length, steps + 1)
    return np.stack([x, np.full_like(x, 2.0), np.zeros_like(x)], axis=-1)


def test_without_noise_odometry_is_the_truth_seen_from_the_start(sim_world):  # noqa: F811
    truth = sim_world.drive.pose
    odom = simulate_odometry(truth, 1 / 300, np.random.default_rng(0), SILENT)
    expected = between(truth[0], truth)
    np.testing.assert_allclose(odom.pose[:, :2], expected[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(odom.pose[:, 2] - expected[:, 2]), 0.0, atol=1e-9)


@pytest.mark.parametrize("sim_world", [{"layout": "twin_rooms", "stand_still": 5.0}], indirect=True)
def test_no_drift_at_all_while_standing_still(sim_world):  # noqa: F811
    still = sim_world.drive.t < 5.0
    assert np.all(sim_world.odometry.pose[still] == 0.0)  # the encoders do not tick: exactly the identity
    assert np.all(sim_world.odometry.v[still[:-1].nonzero()[0]] == 0.0)
    moving = sim_world.odometry.pose[~still]
    assert np.abs(moving[-1, :2]).max() > 1.0


def test_systematic_errors_alone_give_their_exact_drift():
    # 10 m straight: heading drift b * 10 m exactly; the distance is (1 + scale) * 10 m along the
    # curved path, so the end point sits 10 (1 + s) sinc-shortened: check heading and path length.
    noise = replace(SILENT, translation_scale_error=(0.02, 0.02), heading_drift_deg_per_m=(0.5, 0.5))
    odom = simulate_odometry(straight_line(10.0, 3000), 1 / 300, np.random.default_rng(4), noise)
    assert abs(odom.heading_drift_per_m) == pytest.approx(np.deg2rad(0.5))
    assert odom.pose[-1, 2] == pytest.approx(odom.heading_drift_per_m * 10.0, rel=1e-9)
    path = np.sum(np.hypot(*np.diff(odom.pose[:, :2], axis=0).T))
    assert path == pytest.approx(10.0 * (1.0 + odom.translation_scale), rel=1e-9)


def test_heading_random_walk_spread_matches_its_formula():
    # Heading walk alone: the final heading error after D m is N(0, (sigma sqrt(D))^2), whatever the step
    # size. sigma = 0.3 deg / sqrt(m), D = 9 m: std 0.9 deg. 400 runs estimate a std within ~3.5 % (1 SE).
    noise = replace(SILENT, heading_walk_std_deg=0.3)
    rng = np.random.default_rng(11)
    truth = straight_line(9.0, 900)
    finals = np.array([simulate_odometry(truth, 0.01, rng, noise).pose[-1, 2] for _ in range(400)])
    assert np.rad2deg(finals.std()) == pytest.approx(0.9, rel=0.12)  # 3.5 SE
    assert abs(np.rad2deg(finals.mean())) < 4 * 0.9 / np.sqrt(400)


def test_drift_in_the_world_stays_within_the_model_bound(sim_world):  # noqa: F811
    drive, odom = sim_world.drive, sim_world.odometry
    noise = OdometryNoise()
    estimate = compose(sim_world.map_to_odom, odom.pose)  # where odometry alone puts the robot in the map
    distance = np.sum(np.hypot(*np.diff(drive.pose[:, :2], axis=0).T))
    turned = np.sum(np.abs(np.diff(drive.pose[:, 2])))
    heading_error = np.abs(wrap_angle(estimate[:, 2] - drive.pose[:, 2]))
    # Heading: bias b D + rotation scale r * total turn + 5 sigma of the two random walks.
    walk = np.sqrt(
        np.deg2rad(noise.heading_walk_std_deg) ** 2 * distance + np.deg2rad(noise.rotation_walk_std_deg) ** 2 * turned
    )
    heading_bound = abs(odom.heading_drift_per_m) * distance + abs(odom.rotation_scale) * turned + 5 * walk
    assert heading_error.max() <= heading_bound
    # Position: scale error s D + (worst heading error) D + 5 sigma of the translation walk.
    position_error = np.hypot(*(estimate[:, :2] - drive.pose[:, :2]).T)
    position_bound = (
        abs(odom.translation_scale) * distance
        + heading_bound * distance
        + 5 * noise.translation_walk_std * np.sqrt(distance)
    )
    assert position_error.max() <= position_bound
    # And it does drift (errors may cancel for a while, so only ask for a little at the worst moment).
    assert position_error.max() > 0.01 and np.rad2deg(heading_error.max()) > 0.5
    assert np.rad2deg(heading_error[-1]) / distance < 1.0  # deg per m, the ~0.5 deg/m of a real base

"""Issue 9, "a pose for every scan": trajectory.tum holds the TF-tree pose at every scan stamp from the first
filter update on (map -> odom of the latest update at or before the scan (+) odom -> base_link at its stamp), and
issue 10's reference.tum is the reference topic as read, so `evo_ape tum reference.tum trajectory.tum` runs as is.
Checked on the shared generated world (seed 0, 30 s; scans 10 Hz, odometry and ground truth 30 Hz)."""

from __future__ import annotations

import numpy as np
import pytest
from sim_fixtures import make_sim_world
from test_evaluate import _run  # the command parsed and run as on the command line

from prism_loc.evaluation.reference import planar_pose_of
from prism_loc.evaluation.tum import read_tum
from prism_loc.geometry import compose, inverse
from prism_loc.io.log_reader import open_log
from prism_loc.session import Session


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_sim_world(tmp_path_factory)


@pytest.fixture(scope="module")
def session(world):
    session = Session(world.log_path, grid=world.grid)
    session.run_to_end()
    return session


@pytest.fixture(scope="module")
def evaluated(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("every_scan")
    return out, _run(world, out)


def test_a_row_for_every_scan_after_initialisation(world, session):
    trajectory, updates = session.scan_trajectory(), session.update_arrays()
    # Scans before /initialpose wait (no particles); the first one after it is the forced first update.
    assert updates.stamp[0] == world.scan_stamps[world.scan_stamps >= world.initial_pose_stamp][0]
    expected = world.scan_stamps[world.scan_stamps >= world.initial_pose_stamp]
    np.testing.assert_array_equal(trajectory.stamp, expected)
    assert len(trajectory) > 5 * len(updates)  # the motion gate lets about one scan in six update here
    assert np.all(np.isfinite(trajectory.pose))


def test_each_row_is_map_to_odom_of_the_latest_update_composed_with_odometry(session):
    trajectory, updates = session.scan_trajectory(), session.update_arrays()
    rows = np.linspace(0, len(trajectory) - 1, 7).astype(int)  # a few rows, at updates and between them
    for row in rows:
        stamp = trajectory.stamp[row]
        k = int(np.flatnonzero(updates.stamp <= stamp)[-1])  # the latest update at or before the scan
        odom_at_update, odom_now = session.odom_at(updates.stamp[k]), session.odom_at(stamp)
        # laser2d publishes map -> odom = pose (-) odom at the update (nav2_amcl's latest_tf_)
        map_to_odom = compose(updates.pose[k], inverse(odom_at_update))
        np.testing.assert_allclose(trajectory.pose[row], compose(map_to_odom, odom_now), atol=1e-9)
        np.testing.assert_allclose(trajectory.pose[row], session.pose_at(stamp), atol=1e-12)
    # At its own stamp a row is the update's pose; between updates it moves with the odometry.
    at_updates = np.searchsorted(trajectory.stamp, updates.stamp)
    np.testing.assert_allclose(trajectory.pose[at_updates], updates.pose, atol=1e-9)
    assert len(np.unique(trajectory.pose[:, :2], axis=0)) > len(updates)


def test_seeking_back_rebuilds_the_same_rows(world, session):
    replayed = Session(world.log_path, grid=world.grid)
    replayed.run_to_end()
    replayed.seek(world.start_stamp + 12.0)  # restores a snapshot: the scan histories are cut back with it
    assert len(replayed.scan_trajectory()) < len(session.scan_trajectory())
    replayed.run_to_end()
    a, b = replayed.scan_trajectory(), session.scan_trajectory()
    np.testing.assert_array_equal(a.stamp, b.stamp)
    np.testing.assert_array_equal(a.pose, b.pose)


def test_trajectory_tum_is_the_session_rows(session, evaluated):
    out, metrics = evaluated
    tum = read_tum(out / "trajectory.tum")
    trajectory = session.scan_trajectory()
    np.testing.assert_array_equal(tum.stamps, trajectory.stamp)
    np.testing.assert_allclose(tum.poses2d, trajectory.pose, atol=1e-8)  # 9 printed decimals
    assert np.all(tum.positions[:, 2] == 0.0) and np.all(tum.quaternions[:, :2] == 0.0)  # z, roll, pitch 0
    assert metrics["poses"] == len(tum) and metrics["updates"] == len(session.updates)
    np.testing.assert_array_equal(metrics["update_stamps"], session.update_arrays().stamp)


def test_reference_tum_is_the_reference_topic_as_read(world, evaluated):
    out, metrics = evaluated
    reference = read_tum(out / "reference.tum")
    # Independently of the session: every /ground_truth message of the log, its header stamp and planar pose.
    messages = list(open_log(world.log_path).messages(["/ground_truth"]))
    assert len(reference) == len(messages) == metrics["reference"]["samples"] > 0
    np.testing.assert_array_equal(reference.stamps, [m.msg.stamp for m in messages])
    np.testing.assert_allclose(reference.poses2d, np.array([planar_pose_of(m.msg) for m in messages]), atol=1e-8)


def test_same_seed_same_bytes(world, evaluated, tmp_path):
    out, _ = evaluated
    _run(world, tmp_path)
    for name in ("trajectory.tum", "reference.tum"):  # (metrics.json holds wall-clock update times)
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name

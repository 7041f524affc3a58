"""Issue 9, "a pose for every scan": trajectory.tum holds the TF-tree pose at every scan stamp from the first
filter update on (map -> odom of the latest update at or before the scan (+) odom -> base_link at its stamp), and
issue 10's reference.tum is the reference topic as read, so `evo_ape tum reference.tum trajectory.tum` runs as is.
Checked on the shared generated world (seed 0, 30 s; scans 10 Hz, odometry and ground truth 30 Hz)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from sim_fixtures import make_sim_world
from test_evaluate import _run  # the command parsed and run as on the command line

from prism_loc.evaluation.metrics import compute_metrics
from prism_loc.evaluation.pose3d import rotation_angle
from prism_loc.evaluation.reference import ReferencePath, planar_pose_of, pose_of
from prism_loc.evaluation.tum import read_tum
from prism_loc.geometry import compose, inverse, quaternion_from_yaw, quaternion_multiply
from prism_loc.io.log_reader import open_log
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.replay.session import Session

# nav2's motion gate (0.25 m / 0.2 rad): laser2d's defaults update at every scan that moved, and the rows between
# updates (map -> odom of the latest update composed with the odometry) are what these tests check
GATED = replace(Laser2dParams(), update_min_d=0.25, update_min_a=0.2)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_sim_world(tmp_path_factory)


@pytest.fixture(scope="module")
def session(world):
    session = Session(world.log_path, grid=world.grid, params=GATED)
    session.run_to_end()
    return session


@pytest.fixture(scope="module")
def evaluated(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("every_scan")
    return out, _run(world, out, "--set", "update_min_d=0.25", "--set", "update_min_a=0.2")  # GATED, as `session`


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
    replayed = Session(world.log_path, grid=world.grid, params=GATED)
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
    _run(world, tmp_path, "--set", "update_min_d=0.25", "--set", "update_min_a=0.2")
    for name in ("trajectory.tum", "reference.tum"):  # (metrics.json holds wall-clock update times)
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name


def test_a_planar_backend_full_pose_views_are_its_planar_poses_lifted(world, session):
    # laser2d leaves the 3D fields None: every full pose is z = 0 with the yaw-only quaternion of its planar pose.
    trajectory, updates = session.scan_trajectory(), session.update_arrays()
    np.testing.assert_array_equal(trajectory.position[:, :2], trajectory.pose[:, :2])
    assert np.all(trajectory.position[:, 2] == 0.0)
    np.testing.assert_array_equal(trajectory.orientation, quaternion_from_yaw(trajectory.pose[:, 2]))
    np.testing.assert_array_equal(updates.position[:, :2], updates.pose[:, :2])
    assert np.all(updates.position[:, 2] == 0.0)
    # The reference's full view is the messages' poses as given; its planar view is unchanged.
    messages = list(open_log(world.log_path).messages(["/ground_truth"]))
    full = session.reference_poses()
    assert full.shape == (len(messages), 8)
    np.testing.assert_array_equal(full[:, 1:], [np.concatenate(pose_of(m.msg)) for m in messages])
    np.testing.assert_array_equal(session.reference_path()[:, 1:], [planar_pose_of(m.msg) for m in messages])


def test_a_3d_update_gives_full_map_to_odom_rows(world):
    # A backend reporting z = 0.25 m and a 0.05 rad roll on top of laser2d's planar pose (its 3D fields set on
    # each update): map -> odom becomes the full transform pose (*) (odom -> base)^-1, so at each update's own
    # stamp the row is that update's full pose, and the errors against the planar /ground_truth have z = 0.25 m.
    session = Session(world.log_path, grid=world.grid)
    planar_add_scan = session.estimator.add_scan

    def add_scan(msg):
        update = planar_add_scan(msg)
        if update is None:
            return None
        roll = np.array([np.sin(0.025), 0.0, 0.0, np.cos(0.025)])
        orientation = quaternion_multiply(quaternion_from_yaw(update.pose[2]), roll)
        return replace(update, position=np.array([update.pose[0], update.pose[1], 0.25]), orientation=orientation)

    session.estimator.add_scan = add_scan  # the session built this estimator once; no restart follows
    session.run_until(world.start_stamp + 8.0)
    trajectory, updates = session.scan_trajectory(), session.update_arrays()
    assert len(updates) > 3
    rows = np.searchsorted(trajectory.stamp, updates.stamp)
    np.testing.assert_allclose(trajectory.position[rows], updates.position, atol=1e-9)
    np.testing.assert_allclose(rotation_angle(updates.orientation, trajectory.orientation[rows]), 0.0, atol=1e-7)
    np.testing.assert_allclose(trajectory.pose[rows], updates.pose, atol=1e-9)  # ZYX yaw of yaw (*) roll is yaw
    assert np.all(np.abs(trajectory.position[:, 2] - 0.25) < 0.05)  # between updates: tilted odometry moves z
    reference = session.reference_poses()
    reference = ReferencePath.from_full(reference[:, 0], reference[:, 1:4], reference[:, 4:])
    metrics = compute_metrics(
        updates.stamp,
        updates.pose,
        updates.particle_count,
        updates.update_ms,
        reference,
        positions=updates.position,
        orientations=updates.orientation,
    )
    z = metrics["at_updates"]["z_error_m"]["all"]
    assert z["mean"] == pytest.approx(0.25, abs=1e-12) and z["max"] == pytest.approx(0.25, abs=1e-12)
    # rotation: the 0.05 rad roll composed with the small yaw error, so at least 0.05 rad and at most their sum
    rotation, yaw = metrics["at_updates"]["rotation_error_rad"]["all"], metrics["at_updates"]["yaw_error_rad"]["all"]
    assert 0.05 - 1e-9 <= rotation["mean"] <= 0.05 + yaw["max"] + 1e-9

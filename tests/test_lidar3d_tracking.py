"""lidar3d end to end on the bundled maps/sample3d drive, LiDAR only: its /points (and the lidar mount on /tf_static)
against map.pcd, error against /ground_truth; a log of PointCloud2 alone; refused and lost registrations in the
diagnostics; a seek replays bit for bit.

The drive: 1 s at rest, a 1 s start to 1 m/s, east up a ramp (pitch to 13 deg); a 16-ring lidar at 10 Hz whose
sweeps are motion-distorted (each column cast from the pose at its own time). 500 scan points (not 2000) keep the
runs cheap: on the whole 15 s drive they give a mean 3D error of 4.7 mm, max 0.030 m (2000: the same within 1 mm).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from app.commands import evaluate
from prism_loc.geometry import yaw_from_quaternion
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.replay.open_session import open_session

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
CHEAP = ["scan_points=500"]
WINDOW_S = 4.0  # s of the drive replayed: the start from rest to 1 m/s and 2 s at 1 m/s


def _errors(session, updates):
    """(K,) 3D position error (m) of the updates against /ground_truth at their stamps, and the stamps from start."""
    truth = session.reference_poses()
    stamps = np.array([u.stamp for u in updates])
    at = np.column_stack([np.interp(stamps, truth[:, 0], truth[:, k]) for k in (1, 2, 3)])
    return np.linalg.norm(np.array([u.position for u in updates]) - at, axis=1), stamps - session.start


@pytest.fixture(scope="module")
def sample():
    if not (SAMPLE3D / "drive.mcap").exists():
        pytest.skip("maps/sample3d is missing")
    return SAMPLE3D


def _window(sample, overrides):
    session = open_session(sample / "drive.mcap", sample / "map.pcd", "lidar3d", overrides=[*CHEAP, *overrides])
    updates = session.run_until(session.start + WINDOW_S)
    return session, updates


@pytest.fixture(scope="module")
def deskewed(sample):
    return _window(sample, [])


def test_tracks_the_drive_from_the_logs_initial_pose_within_15_mm(deskewed):
    session, updates = deskewed
    errors, since = _errors(session, updates)
    assert len(updates) >= 35  # every scan from the /initialpose at 0.5 s on
    # measured: mean 4 mm, max 5 mm; bound 3x that. A pose taken at the sweep's middle instead of its stamp would be
    # 0.05 m (half the 0.1 s sweep at 1 m/s) ahead from 2 s on.
    assert errors.mean() < 0.015 and errors.max() < 0.015, errors.round(3)
    state = session.estimator.state()
    assert state.level == "OK"
    assert state.diagnostics["deskewed"] == 1.0 and state.diagnostics["sweep_middle"] == pytest.approx(0.05, abs=0.005)
    assert state.twist[0] == pytest.approx(1.0, abs=0.05)  # the drive's 1 m/s, forward in base_link


@pytest.fixture(scope="module")
def points_only(sample, tmp_path_factory):
    """The drive's first 3 s as PointCloud2 and the lidar mount alone (no /odom, /tf, /imu, /gnss, /initialpose),
    with /ground_truth to check against."""
    path = tmp_path_factory.mktemp("points_only") / "points.mcap"
    with Ros2McapWriter(path) as writer, open_log(sample / "drive.mcap") as reader:
        end = reader.index.start + 3.0
        for message in reader.messages(["/points", "/tf_static", "/ground_truth"]):
            if message.log_time <= end:
                writer.write(message.topic, message.msg, log_time=message.log_time)
    return path


def test_a_log_of_pointcloud2_alone_is_tracked_from_a_planar_seed_on_the_ground(sample, points_only):
    session = open_session(points_only, sample / "map.pcd", "lidar3d", overrides=CHEAP)
    assert session.odometry.topic is None and session.odometry.parent is None
    assert session.topics["imu"] is None and session.topics["initialpose"] is None
    truth = session.reference_poses()  # nothing replayed yet
    assert len(truth) == 0
    session.run_until(session.start + 0.5)  # the reference so far
    truth = session.reference_poses()
    planar = np.array([truth[-1, 1], truth[-1, 2], float(yaw_from_quaternion(truth[-1, 4:]))])
    # as a click would: x, y, yaw 0.2 m / 0.05 rad off; z, roll, pitch from the map's ground
    session.post_initial_pose(planar + [0.2, -0.2, 0.05], np.diag([0.25, 0.25, 0.07]))
    updates = session.run_until(session.end)
    errors, _ = _errors(session, updates)
    assert len(updates) >= 24
    assert errors.max() < 0.03, errors.round(3)  # the first registration already pulls 0.28 m in
    state = session.estimator.state()
    assert state.map_to_odom is None  # no odom frame: map -> base_link is the published TF (REP-105)
    assert session.diagnostics().level == "OK", session.diagnostics().message


def test_refused_registrations_warn_then_say_lost_and_a_new_seed_recovers(sample, points_only):
    session = open_session(points_only, sample / "map.pcd", "lidar3d", overrides=CHEAP)
    session.run_until(session.start + 0.5)
    truth = session.reference_poses()
    good = np.array([truth[-1, 1], truth[-1, 2], float(yaw_from_quaternion(truth[-1, 4:]))])
    session.post_initial_pose(good + [200.0, 0.0, 0.0], np.eye(3))  # off the map: no point scores
    levels = []
    for k in range(4):  # the clouds at 0.6, 0.7, 0.8 and 0.9 s, one at a time
        session.run_until(session.start + 0.65 + 0.1 * k)
        levels.append(session.diagnostics())
    assert [d.level for d in levels] == ["WARN", "WARN", "ERROR", "ERROR"]
    assert "refused: no scan point in a map voxel at the predicted pose" in levels[0].message
    assert levels[2].message.startswith("lost: 3 registrations in a row refused (max_refused_scans)")
    state = session.estimator.state()
    assert state.diagnostics["lost_count"] == 1 and state.diagnostics["refused"] == 4
    session.post_initial_pose(good, np.eye(3) * 0.01)
    session.run_until(session.time + 0.3)
    assert session.diagnostics().level == "OK"


def test_a_seek_back_replays_the_same_bytes(sample, points_only):
    session = open_session(points_only, sample / "map.pcd", "lidar3d", overrides=CHEAP)
    session.run_until(session.start + 0.5)
    truth = session.reference_poses()
    session.post_initial_pose(np.array([truth[-1, 1], truth[-1, 2], 0.0]), np.eye(3) * 0.01)
    first = session.run_until(session.start + 1.65)
    session.seek(session.start + 1.05)
    again = session.run_until(session.start + 1.65)
    tail = [u for u in first if u.stamp > session.start + 1.05]
    assert len(again) == len(tail) == 6
    for a, b in zip(tail, again, strict=True):
        assert a.position.tobytes() == b.position.tobytes() and a.orientation.tobytes() == b.orientation.tobytes()


def test_evaluate_takes_a_six_dof_initial_pose_on_a_pointcloud2_log(sample, points_only, tmp_path):
    # the drive stands still at (-2.5, -7, 0), level, facing +x, for its first second: seeded there 6-DoF, 0.1 m and
    # 0.05 rad off in every coordinate, by the command line as a user would
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    out = tmp_path / "out"
    seed = ["-2.4", "-6.9", "0.1", "0.05", "-0.05", "0.05"]
    args = parser.parse_args(["--map", str(sample / "map.pcd"), "--log", str(points_only), "--backend", "lidar3d",
                              "--set", "scan_points=500", "--initial-pose", *seed, "--out", str(out)])  # fmt: skip
    assert evaluate.run(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run"]["initial_pose"] == [float(v) for v in seed]
    assert metrics["updates"] == metrics["reference"]["matched_updates"] >= 25  # every scan from the first on
    assert metrics["translation_error_m"]["all"]["max"] < 0.03, metrics["translation_error_m"]  # measured 6 mm

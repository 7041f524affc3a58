"""A backend that needs no wheel odometry (fusion3d: IMU + GNSS) opens a log that has none, and its trajectory
is the filter's own map -> base_link; a backend that needs odometry still refuses such a log by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.replay.open_session import open_session

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
DATUM = ["datum_latitude=48.2629", "datum_longitude=11.6681", "datum_altitude=480"]


@pytest.fixture(scope="module")
def imu_gnss_log(tmp_path_factory):
    if not (SAMPLE3D / "drive.mcap").exists():
        pytest.skip("maps/sample3d is missing")
    path = tmp_path_factory.mktemp("no_odom") / "imu_gnss.mcap"
    with Ros2McapWriter(path) as writer, open_log(SAMPLE3D / "drive.mcap") as reader:
        for message in reader.messages():
            if message.topic in ("/imu", "/gnss", "/points", "/ground_truth", "/tf_static"):  # no /odom, /tf
                writer.write(message.topic, message.msg, log_time=message.log_time)
    return path


def test_fusion3d_runs_on_imu_and_gnss_alone(imu_gnss_log):
    session = open_session(imu_gnss_log, backend="fusion3d", overrides=DATUM)
    assert session.odometry.topic is None and session.odometry.parent is None
    session.run_to_end()
    trajectory, updates = session.scan_trajectory(), session.update_arrays()
    assert len(trajectory.stamp) == len(updates.stamp) > 20  # a row per update: there are no scans
    np.testing.assert_array_equal(trajectory.position, updates.position)
    truth = session.reference_poses()
    at = np.interp(trajectory.stamp, truth[:, 0], truth[:, 1])
    assert np.median(np.abs(trajectory.position[:, 0] - at)) < 0.5  # tracks the ground truth in x


def test_a_backend_that_needs_odometry_names_what_is_missing(imu_gnss_log):
    with pytest.raises(UserError, match=r"imu_gnss\.mcap: no odometry: no nav_msgs/msg/Odometry topic and no /tf"):
        open_session(imu_gnss_log, map_path=SAMPLE3D / "map.pcd", backend="ndt3d")

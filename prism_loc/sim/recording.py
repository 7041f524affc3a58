"""The simulated drive as ROS 2 messages, written in log-time order like `ros2 bag record` would.

Log time is when a message would reach the recorder: a scan is published when its rotation ends
(stamp + scan_time), so its log time lags its stamp by 0.1 s as with real lidar drivers; everything
else is logged at its stamp. Ties keep the order the messages were made in, so the file is
deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prism_loc.geometry import quaternion_from_yaw
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.maps.grid_message import message_from_grid
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import (
    LaserScan,
    Odometry,
    PoseStamped,
    PoseWithCovarianceStamped,
    TFMessage,
    Transform,
    Twist,
)
from prism_loc.sim.lidar import LidarModel

# Odometry covariances as a diff-drive controller reports them: x, y, yaw meaningful; z, roll, pitch
# "unused" with a huge variance (the ros2_controllers diff_drive_controller convention).
ODOM_POSE_VARIANCE = (1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-2)  # m^2, m^2, -, -, -, rad^2
ODOM_TWIST_VARIANCE = (1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-2)  # (m/s)^2, ..., (rad/s)^2
WRITE_PROGRESS_EVERY = 500  # messages


@dataclass
class LogPlan:
    """Everything the log carries, as arrays; times are seconds after `start_stamp`."""

    start_stamp: float  # s
    grid: OccupancyGrid
    base_link_height: float  # m, base_footprint -> base_link
    laser_in_base_link: tuple[float, float, float, float]  # x, y, z (m), yaw (rad)
    state_times: np.ndarray  # (N,) s: /odom, /tf, /ground_truth, /cmd_vel
    truth_pose: np.ndarray  # (N, 3) map -> base_footprint
    odom_pose: np.ndarray  # (N, 3) odom -> base_footprint
    odom_velocity: np.ndarray  # (N, 2) m/s, rad/s in base_footprint
    command: np.ndarray  # (N, 2) m/s, rad/s commanded
    scan_times: np.ndarray  # (K,) s, first-beam stamps
    ranges: np.ndarray  # (K, B) float32
    lidar: LidarModel
    initial_pose_time: float  # s
    initial_pose: np.ndarray  # (3,)
    initial_covariance: np.ndarray  # (6, 6)


def _lift(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.array([pose[0], pose[1], 0.0]), quaternion_from_yaw(pose[2])


def _messages(plan: LogPlan) -> list[tuple[float, int, str, object]]:
    """(log time s, creation order, topic, message) for the whole log, unsorted."""
    t0 = plan.start_stamp
    out: list[tuple[float, int, str, object]] = []

    def add(log_time: float, topic: str, msg: object) -> None:
        out.append((log_time, len(out), topic, msg))

    lx, ly, lz, lyaw = plan.laser_in_base_link
    static = TFMessage(
        transforms=[
            Transform(
                t0,
                "base_footprint",
                "base_link",
                np.array([0.0, 0.0, plan.base_link_height]),
                np.array([0.0, 0.0, 0.0, 1.0]),
            ),
            Transform(t0, "base_link", "laser", np.array([lx, ly, lz]), quaternion_from_yaw(lyaw)),
        ],
        static=True,
    )
    add(t0, "/tf_static", static)
    add(t0, "/map", message_from_grid(plan.grid, t0))
    position, orientation = _lift(plan.initial_pose)
    stamp = t0 + plan.initial_pose_time
    add(stamp, "/initialpose", PoseWithCovarianceStamped(stamp, "map", position, orientation, plan.initial_covariance))

    pose_cov = np.diag(ODOM_POSE_VARIANCE)
    twist_cov = np.diag(ODOM_TWIST_VARIANCE)
    for k, rel in enumerate(plan.state_times):  # one message per state, ~30 per second
        stamp = t0 + float(rel)
        position, orientation = _lift(plan.odom_pose[k])
        v, w = plan.odom_velocity[k]
        add(
            stamp,
            "/odom",
            Odometry(
                stamp,
                "odom",
                "base_footprint",
                position,
                orientation,
                pose_cov,
                np.array([v, 0.0, 0.0]),
                np.array([0.0, 0.0, w]),
                twist_cov,
            ),
        )
        add(stamp, "/tf", TFMessage([Transform(stamp, "odom", "base_footprint", position, orientation)], static=False))
        truth_position, truth_orientation = _lift(plan.truth_pose[k])
        add(stamp, "/ground_truth", PoseStamped(stamp, "map", truth_position, truth_orientation))
        cv, cw = plan.command[k]
        add(stamp, "/cmd_vel", Twist(stamp, np.array([cv, 0.0, 0.0]), np.array([0.0, 0.0, cw])))

    lidar = plan.lidar
    for k, rel in enumerate(plan.scan_times):
        stamp = t0 + float(rel)
        scan = LaserScan(
            stamp=stamp,
            frame_id="laser",
            angle_min=lidar.angle_min,
            angle_max=lidar.angle_max,
            angle_increment=lidar.angle_increment,
            time_increment=lidar.time_increment,
            scan_time=lidar.scan_time,
            range_min=lidar.range_min,
            range_max=lidar.range_max,
            ranges=plan.ranges[k],
            intensities=np.zeros(0, dtype=np.float32),
        )
        add(stamp + lidar.scan_time, "/scan", scan)
    return out


def write_log(path: Path, plan: LogPlan, progress: Callable[[str, int, int], None] | None = None) -> dict[str, int]:
    """Write the MCAP; returns the number of messages per topic."""
    messages = sorted(_messages(plan), key=lambda m: (m[0], m[1]))
    with Ros2McapWriter(path) as writer:
        for i, (log_time, _order, topic, msg) in enumerate(messages):
            writer.write(topic, msg, log_time=log_time)
            if progress is not None and ((i + 1) % WRITE_PROGRESS_EVERY == 0 or i + 1 == len(messages)):
                progress("writing", i + 1, len(messages))
        counts = dict(writer.counts)
    return counts

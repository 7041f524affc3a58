"""The 3D drive as ROS 2 messages, written in log-time order like `ros2 bag record` would.

A sweep is published when its revolution ends, so /points is logged at stamp + scan_time; everything else
at its stamp. Ties keep the order the messages were made in, so the file is deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from prism_loc.geometry import quaternion_from_yaw
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.messages import (
    Imu,
    NavSatFix,
    Odometry,
    PointCloud,
    PoseStamped,
    PoseWithCovarianceStamped,
    TFMessage,
    Transform,
)
from prism_loc.sim.recording import ODOM_POSE_VARIANCE, ODOM_TWIST_VARIANCE, WRITE_PROGRESS_EVERY

GNSS_STATUS_GBAS = 2  # sensor_msgs/NavSatStatus STATUS_GBAS_FIX: how an RTK fixed solution is reported here
GNSS_SERVICE_GPS = 1  # SERVICE_GPS
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2


@dataclass
class Mount:
    """A static transform base_link -> `frame`."""

    frame: str
    translation: np.ndarray  # (3,) m
    rotation: np.ndarray  # (3, 3)

    def quaternion(self) -> np.ndarray:
        return Rotation.from_matrix(self.rotation).as_quat()


@dataclass
class LogPlan3d:
    """Everything the log carries, as arrays; times are seconds after `start_stamp`."""

    start_stamp: float  # s
    mounts: list[Mount]
    state_times: np.ndarray  # (N,) s: /odom, /tf, /ground_truth
    truth_position: np.ndarray  # (N, 3) map -> base_link
    truth_quaternion: np.ndarray  # (N, 4) xyzw
    odom_pose: np.ndarray  # (N, 3) odom -> base_link, planar
    odom_velocity: np.ndarray  # (N, 2) m/s, rad/s
    scan_times: np.ndarray  # (K,) s, first-column stamps
    scans: list[tuple[np.ndarray, np.ndarray]]  # per scan: points (M, 3) float32, times (M,) s
    scan_time: float  # s, one revolution
    imu_times: np.ndarray  # (I,)
    imu_angular_velocity: np.ndarray  # (I, 3)
    imu_linear_acceleration: np.ndarray  # (I, 3)
    imu_gyro_var: float  # (rad/s)^2
    imu_accel_var: float  # (m/s^2)^2
    gnss_times: np.ndarray  # (G,)
    gnss_geodetic: np.ndarray  # (G, 3) deg, deg, m
    gnss_variance: np.ndarray  # (3,) m^2, east, north, up
    initial_pose_time: float | None  # s; None: no /initialpose
    initial_position: np.ndarray  # (3,)
    initial_quaternion: np.ndarray  # (4,)
    initial_covariance: np.ndarray  # (6, 6)


def _messages(plan: LogPlan3d) -> list[tuple[float, int, str, object]]:
    t0 = plan.start_stamp
    out: list[tuple[float, int, str, object]] = []

    def add(log_time: float, topic: str, msg: object) -> None:
        out.append((log_time, len(out), topic, msg))

    static = [Transform(t0, "base_link", m.frame, m.translation.copy(), m.quaternion()) for m in plan.mounts]
    add(t0, "/tf_static", TFMessage(static, static=True))
    if plan.initial_pose_time is not None:
        stamp = t0 + plan.initial_pose_time
        add(
            stamp,
            "/initialpose",
            PoseWithCovarianceStamped(
                stamp, "map", plan.initial_position, plan.initial_quaternion, plan.initial_covariance
            ),
        )
    pose_cov, twist_cov = np.diag(ODOM_POSE_VARIANCE), np.diag(ODOM_TWIST_VARIANCE)
    odom_q = quaternion_from_yaw(plan.odom_pose[:, 2])
    for k, rel in enumerate(plan.state_times):  # 50 per second
        stamp = t0 + float(rel)
        position = np.array([plan.odom_pose[k, 0], plan.odom_pose[k, 1], 0.0])
        v, w = plan.odom_velocity[k]
        odom = Odometry(
            stamp,
            "odom",
            "base_link",
            position,
            odom_q[k],
            pose_cov,
            np.array([v, 0, 0.0]),
            np.array([0, 0, w]),
            twist_cov,
        )
        add(stamp, "/odom", odom)
        add(stamp, "/tf", TFMessage([Transform(stamp, "odom", "base_link", position, odom_q[k])], static=False))
        add(stamp, "/ground_truth", PoseStamped(stamp, "map", plan.truth_position[k], plan.truth_quaternion[k]))
    gyro_cov, accel_cov = np.eye(3) * plan.imu_gyro_var, np.eye(3) * plan.imu_accel_var
    no_orientation = np.diag([-1.0, 0.0, 0.0])  # REP-145: orientation not given
    for k, rel in enumerate(plan.imu_times):  # 200 per second
        stamp = t0 + float(rel)
        imu = Imu(
            stamp,
            "imu",
            np.array([0.0, 0.0, 0.0, 1.0]),
            plan.imu_angular_velocity[k],
            plan.imu_linear_acceleration[k],
            no_orientation,
            gyro_cov,
            accel_cov,
        )
        add(stamp, "/imu", imu)
    gnss_cov = np.diag(plan.gnss_variance)
    for k, rel in enumerate(plan.gnss_times):
        stamp = t0 + float(rel)
        lat, lon, alt = plan.gnss_geodetic[k]
        fix = NavSatFix(
            stamp,
            "gnss",
            float(lat),
            float(lon),
            float(alt),
            GNSS_STATUS_GBAS,
            GNSS_SERVICE_GPS,
            gnss_cov,
            COVARIANCE_TYPE_DIAGONAL_KNOWN,
        )
        add(stamp, "/gnss", fix)
    for k, rel in enumerate(plan.scan_times):
        stamp = t0 + float(rel)
        points, times = plan.scans[k]
        add(stamp + plan.scan_time, "/points", PointCloud(stamp, "lidar", points, time=times))
    return out


def write_log(path, plan: LogPlan3d, progress: Callable[[str, int, int], None] | None = None) -> dict[str, int]:
    """Write the MCAP; returns the number of messages per topic."""
    messages = sorted(_messages(plan), key=lambda m: (m[0], m[1]))
    with Ros2McapWriter(path) as writer:
        for i, (log_time, _order, topic, msg) in enumerate(messages):
            writer.write(topic, msg, log_time=log_time)
            if progress is not None and ((i + 1) % WRITE_PROGRESS_EVERY == 0 or i + 1 == len(messages)):
                progress("writing", i + 1, len(messages))
        counts = dict(writer.counts)
    return counts

"""The `prism_loc.messages` dataclasses and the estimators' results -> nested dicts with the ROS 2 field names.

The inverse of `ros_convert.from_ros`: numpy arrays for array fields, ready for `Ros2McapWriter`.
Stamps are written as builtin_interfaces/Time (sec, nanosec), rounded to the nanosecond.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from prism_loc import messages as m
from prism_loc.io.pointcloud2 import cloud_to_ros_fields

ROS_TYPE_OF: dict[type, str] = {cls: name for name, cls in m.ROS_TYPES.items()}


def stamp_to_ros(stamp: float) -> dict[str, int]:
    """Seconds -> {'sec', 'nanosec'} rounded to the nanosecond (nanosec in [0, 1e9))."""
    sec = math.floor(stamp)
    nanosec = round((stamp - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return {"sec": int(sec), "nanosec": int(nanosec)}


def _header(stamp: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": stamp_to_ros(stamp), "frame_id": frame_id}


def _xyz(v: np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _xyzw(q: np.ndarray) -> dict[str, float]:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _flat(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).reshape(-1)


def _pose(position: np.ndarray, orientation: np.ndarray) -> dict[str, Any]:
    return {"position": _xyz(position), "orientation": _xyzw(orientation)}


def to_ros_dict(msg: Any) -> dict[str, Any]:
    """A `prism_loc.messages` dataclass -> nested dict with the ROS 2 field names (inverse of from_ros)."""
    if isinstance(msg, m.LaserScan):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            **{k: float(getattr(msg, k)) for k in ("angle_min", "angle_max", "angle_increment", "time_increment")},
            **{k: float(getattr(msg, k)) for k in ("scan_time", "range_min", "range_max")},
            "ranges": np.asarray(msg.ranges, dtype=np.float32),
            "intensities": np.asarray(msg.intensities, dtype=np.float32),
        }
    if isinstance(msg, m.PointCloud):
        return {"header": _header(msg.stamp, msg.frame_id), **cloud_to_ros_fields(msg)}
    if isinstance(msg, m.Imu):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            "orientation": _xyzw(msg.orientation),
            "orientation_covariance": _flat(msg.orientation_covariance),
            "angular_velocity": _xyz(msg.angular_velocity),
            "angular_velocity_covariance": _flat(msg.angular_velocity_covariance),
            "linear_acceleration": _xyz(msg.linear_acceleration),
            "linear_acceleration_covariance": _flat(msg.linear_acceleration_covariance),
        }
    if isinstance(msg, m.NavSatFix):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            "status": {"status": int(msg.status), "service": int(msg.service)},
            "latitude": float(msg.latitude),
            "longitude": float(msg.longitude),
            "altitude": float(msg.altitude),
            "position_covariance": _flat(msg.position_covariance),
            "position_covariance_type": int(msg.position_covariance_type),
        }
    if isinstance(msg, m.Odometry):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            "child_frame_id": msg.child_frame_id,
            "pose": {"pose": _pose(msg.position, msg.orientation), "covariance": _flat(msg.pose_covariance)},
            "twist": {
                "twist": {"linear": _xyz(msg.linear_velocity), "angular": _xyz(msg.angular_velocity)},
                "covariance": _flat(msg.twist_covariance),
            },
        }
    if isinstance(msg, m.TFMessage):
        return {
            "transforms": [
                {
                    "header": _header(t.stamp, t.frame_id),
                    "child_frame_id": t.child_frame_id,
                    "transform": {"translation": _xyz(t.translation), "rotation": _xyzw(t.rotation)},
                }
                for t in msg.transforms
            ]
        }
    if isinstance(msg, m.PoseStamped):
        return {"header": _header(msg.stamp, msg.frame_id), "pose": _pose(msg.position, msg.orientation)}
    if isinstance(msg, m.PoseWithCovarianceStamped):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            "pose": {"pose": _pose(msg.position, msg.orientation), "covariance": _flat(msg.covariance)},
        }
    if isinstance(msg, m.OccupancyGridMsg):
        return {
            "header": _header(msg.stamp, msg.frame_id),
            "info": {
                "map_load_time": stamp_to_ros(msg.stamp),
                "resolution": float(msg.resolution),
                "width": int(msg.width),
                "height": int(msg.height),
                "origin": _pose(msg.origin_position, msg.origin_orientation),
            },
            "data": np.asarray(msg.data, dtype=np.int8).reshape(-1),
        }
    if isinstance(msg, m.Twist):
        return {"linear": _xyz(msg.linear), "angular": _xyz(msg.angular)}
    raise TypeError(f"to_ros_dict: {type(msg).__name__} is not a prism_loc.messages type")


# --- result types written as dicts (`Ros2McapWriter.write_dict`); they have no dataclass, since nothing reads them


def particle_cloud_dict(stamp: float, frame_id: str, particles: np.ndarray, weights: np.ndarray) -> dict[str, Any]:
    """nav2_msgs/msg/ParticleCloud of planar particles (N, 3) x y yaw and weights (N,), as nav2_amcl publishes it
    (z = 0, yaw-only quaternions); `particles` as an (N, 8) block: position, orientation x y z w, weight."""
    particles = np.asarray(particles, dtype=float).reshape(-1, 3)
    half = 0.5 * particles[:, 2]
    zeros = np.zeros(len(particles))
    block = np.column_stack(
        [particles[:, :2], zeros, zeros, zeros, np.sin(half), np.cos(half), np.asarray(weights, dtype=float)]
    )
    return {"header": _header(stamp, frame_id), "particles": block}


def pose_array_dict(stamp: float, frame_id: str, poses: np.ndarray) -> dict[str, Any]:
    """geometry_msgs/msg/PoseArray of planar poses (K, 3) x y yaw (z = 0, yaw-only quaternions)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    return {
        "header": _header(stamp, frame_id),
        "poses": [_pose((x, y, 0.0), (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))) for x, y, yaw in poses],
    }


# diagnostic_msgs/DiagnosticStatus levels (bytes in the message)
DIAGNOSTIC_LEVELS = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}


def diagnostic_array_dict(
    stamp: float, name: str, level: str, message: str, values: dict[str, Any], hardware_id: str = ""
) -> dict[str, Any]:
    """diagnostic_msgs/msg/DiagnosticArray with one DiagnosticStatus; `level` "OK" / "WARN" / "ERROR" / "STALE",
    `values` as KeyValue strings (numbers by `str`: the shortest text that reads back to the same float)."""
    status = {
        "level": DIAGNOSTIC_LEVELS[level],
        "name": name,
        "message": message,
        "hardware_id": hardware_id,
        "values": [{"key": str(k), "value": str(v)} for k, v in values.items()],
    }
    return {"header": _header(stamp, ""), "status": [status]}

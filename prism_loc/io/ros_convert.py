"""Decoded ROS messages <-> the plain-array dataclasses of `prism_loc.messages`.

`from_ros` reads any object with the ROS field names as attributes: mcap_ros2's decoded messages,
rosbags' message classes (ROS 1 and ROS 2), or SimpleNamespaces in tests. Arrays may be lists, bytes
or numpy arrays. `to_ros_dict` is the inverse: nested dicts with the ROS 2 field names, numpy arrays
for array fields, ready for `Ros2McapWriter`.
Stamps: builtin_interfaces/Time is (sec, nanosec), read as sec + nanosec * 1e-9 seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from prism_loc import messages as m
from prism_loc.errors import UserError
from prism_loc.io.pointcloud2 import cloud_from_ros, cloud_to_ros_fields

ROS_TYPE_OF: dict[type, str] = {cls: name for name, cls in m.ROS_TYPES.items()}


def normalize_ros_type(ros_type: str) -> str:
    """'sensor_msgs/LaserScan' (ROS 1) -> 'sensor_msgs/msg/LaserScan' (ROS 2); ROS 2 names unchanged."""
    parts = ros_type.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return ros_type.strip()


def stamp_from_ros(t: Any) -> float:
    # ROS 1 through rosbags also arrives as (sec, nanosec); a raw ROS 1 time would be (secs, nsecs).
    sec = getattr(t, "sec", None)
    if sec is None:
        return float(t.secs) + float(t.nsecs) * 1e-9
    return float(sec) + float(t.nanosec) * 1e-9


def stamp_to_ros(stamp: float) -> dict[str, int]:
    """Seconds -> {'sec', 'nanosec'} rounded to the nanosecond (nanosec in [0, 1e9))."""
    sec = math.floor(stamp)
    nanosec = round((stamp - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return {"sec": int(sec), "nanosec": int(nanosec)}


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _quat(q: Any) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def _square(values: Any, n: int) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(n, n).copy()


def _float32(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).copy()


def _laser_scan(obj: Any, **_: Any) -> m.LaserScan:
    return m.LaserScan(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        angle_min=float(obj.angle_min),
        angle_max=float(obj.angle_max),
        angle_increment=float(obj.angle_increment),
        time_increment=float(obj.time_increment),
        scan_time=float(obj.scan_time),
        range_min=float(obj.range_min),
        range_max=float(obj.range_max),
        ranges=_float32(obj.ranges),
        intensities=_float32(obj.intensities),
    )


def _point_cloud(obj: Any, topic: str | None = None, **_: Any) -> m.PointCloud:
    return cloud_from_ros(obj, stamp_from_ros(obj.header.stamp), obj.header.frame_id, topic or "")


def _imu(obj: Any, **_: Any) -> m.Imu:
    return m.Imu(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        orientation=_quat(obj.orientation),
        angular_velocity=_vec(obj.angular_velocity),
        linear_acceleration=_vec(obj.linear_acceleration),
        orientation_covariance=_square(obj.orientation_covariance, 3),
        angular_velocity_covariance=_square(obj.angular_velocity_covariance, 3),
        linear_acceleration_covariance=_square(obj.linear_acceleration_covariance, 3),
    )


def _nav_sat_fix(obj: Any, **_: Any) -> m.NavSatFix:
    return m.NavSatFix(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        latitude=float(obj.latitude),
        longitude=float(obj.longitude),
        altitude=float(obj.altitude),
        status=int(obj.status.status),
        service=int(obj.status.service),
        position_covariance=_square(obj.position_covariance, 3),
        position_covariance_type=int(obj.position_covariance_type),
    )


def _odometry(obj: Any, **_: Any) -> m.Odometry:
    return m.Odometry(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        child_frame_id=obj.child_frame_id,
        position=_vec(obj.pose.pose.position),
        orientation=_quat(obj.pose.pose.orientation),
        pose_covariance=_square(obj.pose.covariance, 6),
        linear_velocity=_vec(obj.twist.twist.linear),
        angular_velocity=_vec(obj.twist.twist.angular),
        twist_covariance=_square(obj.twist.covariance, 6),
    )


def _tf_message(obj: Any, topic: str | None = None, **_: Any) -> m.TFMessage:
    transforms = [
        m.Transform(
            stamp=stamp_from_ros(t.header.stamp),
            frame_id=t.header.frame_id,
            child_frame_id=t.child_frame_id,
            translation=_vec(t.transform.translation),
            rotation=_quat(t.transform.rotation),
        )
        for t in obj.transforms
    ]
    return m.TFMessage(transforms=transforms, static=topic == "/tf_static")


def _pose_stamped(obj: Any, **_: Any) -> m.PoseStamped:
    return m.PoseStamped(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        position=_vec(obj.pose.position),
        orientation=_quat(obj.pose.orientation),
    )


def _pose_with_covariance_stamped(obj: Any, **_: Any) -> m.PoseWithCovarianceStamped:
    return m.PoseWithCovarianceStamped(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        position=_vec(obj.pose.pose.position),
        orientation=_quat(obj.pose.pose.orientation),
        covariance=_square(obj.pose.covariance, 6),
    )


def _occupancy_grid(obj: Any, topic: str | None = None, **_: Any) -> m.OccupancyGridMsg:
    info = obj.info
    width, height = int(info.width), int(info.height)
    data = np.frombuffer(memoryview(obj.data), dtype=np.int8) if isinstance(obj.data, bytes) else obj.data
    data = np.asarray(data).astype(np.int8)
    if data.size != width * height:
        raise UserError(f"OccupancyGrid on {topic or '?'}: {data.size} cells, expected width*height = {width * height}")
    return m.OccupancyGridMsg(
        stamp=stamp_from_ros(obj.header.stamp),
        frame_id=obj.header.frame_id,
        # resolution is float32 in the message: take the shortest decimal that rounds to it, which is
        # what map.yaml said (0.05, not 0.0500000007), so cell edges computed from it match the file.
        resolution=float(np.format_float_positional(np.float32(info.resolution), unique=True)),
        width=width,
        height=height,
        origin_position=_vec(info.origin.position),
        origin_orientation=_quat(info.origin.orientation),
        data=data.reshape(height, width),
    )


def _twist(obj: Any, log_time: float | None = None, **_: Any) -> m.Twist:
    # geometry_msgs/Twist has no header: the only time it has is when it was logged.
    return m.Twist(stamp=float(log_time or 0.0), linear=_vec(obj.linear), angular=_vec(obj.angular))


FROM_ROS: dict[str, Callable[..., Any]] = {
    "sensor_msgs/msg/LaserScan": _laser_scan,
    "sensor_msgs/msg/PointCloud2": _point_cloud,
    "sensor_msgs/msg/Imu": _imu,
    "sensor_msgs/msg/NavSatFix": _nav_sat_fix,
    "nav_msgs/msg/Odometry": _odometry,
    "tf2_msgs/msg/TFMessage": _tf_message,
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": _pose_with_covariance_stamped,
    "nav_msgs/msg/OccupancyGrid": _occupancy_grid,
    "geometry_msgs/msg/Twist": _twist,
}


def is_supported(ros_type: str) -> bool:
    return normalize_ros_type(ros_type) in FROM_ROS


def from_ros(ros_type: str, obj: Any, topic: str | None = None, log_time: float | None = None) -> Any:
    """A decoded ROS message -> its `prism_loc.messages` dataclass.

    `topic` decides TFMessage.static (/tf_static) and names the topic in errors; `log_time` (s) is the
    stamp of a Twist, which has no header.
    """
    convert = FROM_ROS.get(normalize_ros_type(ros_type))
    if convert is None:
        raise UserError(f"topic {topic or '?'}: type {ros_type} is not supported (supported: {', '.join(FROM_ROS)})")
    return convert(obj, topic=topic, log_time=log_time)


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

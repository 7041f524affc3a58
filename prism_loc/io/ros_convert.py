"""Decoded ROS messages -> the plain-array dataclasses of `prism_loc.messages` (the inverse is `ros_dicts`).

`from_ros` reads any object with the ROS field names as attributes: mcap_ros2's decoded messages,
rosbags' message classes (ROS 1 and ROS 2), or SimpleNamespaces in tests. Arrays may be lists, bytes
or numpy arrays.
Stamps: builtin_interfaces/Time is (sec, nanosec), read as sec + nanosec * 1e-9 seconds.
Every number an estimator uses is checked on the way in (`message_checks`): a message that fails raises
`BadMessage` naming topic, stamp and field, and a quaternion within tf2's tolerance of unit length is normalised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from prism_loc import messages as m
from prism_loc.errors import BadMessage, UserError
from prism_loc.io.message_checks import (
    ACCELERATION_BOUND,
    COVARIANCE_BOUND,
    POSITION_BOUND,
    VELOCITY_BOUND,
    Checker,
    as_float,
    as_floats,
    check_scan_geometry,
    check_stamp_lead,
    floats_of,
)
from prism_loc.io.pointcloud2 import cloud_from_ros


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


def _float32(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).copy()


def _checker(obj: Any, topic: str | None, ros_type: str) -> tuple[Checker, float]:
    """The checks of a message with a header: its stamp first, since every later error names it."""
    check = Checker(topic or ros_type)
    check.stamp_value = stamp = _stamp(check, "header.stamp", obj.header.stamp)  # named in the errors from here on
    return check, stamp


def _stamp(check: Checker, field: str, t: Any) -> float:
    try:
        stamp = stamp_from_ros(t)
    except (TypeError, ValueError, OverflowError, AttributeError):
        stamp = math.nan
    return check.stamp(field, stamp)


def _checked_pose(check: Checker, field: str, pose: Any) -> tuple[np.ndarray, np.ndarray]:
    position = check.vector(f"{field}.position", pose.position, POSITION_BOUND, "m")
    return position, check.quaternion(f"{field}.orientation", pose.orientation)


def _laser_scan(obj: Any, topic: str | None = None, **_: Any) -> m.LaserScan:
    check, stamp = _checker(obj, topic, "LaserScan")
    ranges = _float32(obj.ranges)  # NaN / inf returns are data (REP-117), not errors
    return m.LaserScan(
        stamp=stamp,
        frame_id=obj.header.frame_id,
        **check_scan_geometry(check, obj, len(ranges)),
        ranges=ranges,
        intensities=_float32(obj.intensities),
    )


def _point_cloud(obj: Any, topic: str | None = None, **_: Any) -> m.PointCloud:
    _, stamp = _checker(obj, topic, "PointCloud2")
    return cloud_from_ros(obj, stamp, obj.header.frame_id, topic or "")


IMU_COVARIANCES = ("orientation_covariance", "angular_velocity_covariance", "linear_acceleration_covariance")


def _imu(obj: Any, topic: str | None = None, **_: Any) -> m.Imu:
    """REP-145: a covariance whose first element is -1 says the quantity is not given; it is then not checked."""
    check, stamp = _checker(obj, topic, "Imu")
    values = (obj.orientation_covariance, obj.angular_velocity_covariance, obj.linear_acceleration_covariance)
    orientation_cov, angular_cov, linear_cov = check.covariances(IMU_COVARIANCES, values, 3)
    # the raw values only of what is not given (200 Hz of IMU read each given vector twice, issue 22)
    if orientation_cov[0, 0] != -1.0:
        orientation = check.quaternion("orientation", obj.orientation)
    else:
        orientation = _quat_raw(obj.orientation)
    if angular_cov[0, 0] != -1.0:
        angular_velocity = check.vector("angular_velocity", obj.angular_velocity, VELOCITY_BOUND, "rad/s")
    else:
        angular_velocity = _vec_raw(obj.angular_velocity)
    if linear_cov[0, 0] != -1.0:
        linear_acceleration = check.vector("linear_acceleration", obj.linear_acceleration, ACCELERATION_BOUND, "m/s^2")
    else:
        linear_acceleration = _vec_raw(obj.linear_acceleration)
    return m.Imu(stamp, obj.header.frame_id, orientation, angular_velocity, linear_acceleration, orientation_cov,
                 angular_cov, linear_cov)  # fmt: skip


def _nav_sat_fix(obj: Any, topic: str | None = None, **_: Any) -> m.NavSatFix:
    """Latitude and longitude are checked when status says there is a fix (>= 0); altitude may be NaN (the message
    definition: "quiet NaN if no altitude is available"); the covariance is checked unless its type is 0, unknown."""
    check, stamp = _checker(obj, topic, "NavSatFix")
    status = check.integer("status.status", obj.status.status, -128, 127)
    covariance_type = check.integer("position_covariance_type", obj.position_covariance_type, 0, 255)
    latitude, longitude, altitude = (as_float(v) for v in (obj.latitude, obj.longitude, obj.altitude))
    covariance = as_floats(obj.position_covariance, 9)
    if status >= 0:
        latitude = check.number("latitude", latitude, 90.0, "deg")
        longitude = check.number("longitude", longitude, 180.0, "deg")
        if not (math.isnan(altitude) or abs(altitude) <= POSITION_BOUND):
            check.fail("altitude", altitude, f"a finite height with |altitude| <= {POSITION_BOUND:g} m, or NaN")
        if covariance_type != 0:
            covariance = check.covariance("position_covariance", covariance, 3).reshape(-1)
    return m.NavSatFix(
        stamp=stamp,
        frame_id=obj.header.frame_id,
        latitude=latitude,
        longitude=longitude,
        altitude=altitude,
        status=status,
        service=check.integer("status.service", obj.status.service, 0, 65535),
        position_covariance=covariance.reshape(3, 3).copy() if covariance.size == 9 else np.full((3, 3), np.nan),
        position_covariance_type=covariance_type,
    )


def _odometry(obj: Any, topic: str | None = None, **_: Any) -> m.Odometry:
    check, stamp = _checker(obj, topic, "Odometry")
    position, orientation = _checked_pose(check, "pose.pose", obj.pose.pose)
    # Both covariances in one check where both pass it; else each in the fields' order below, so the first bad
    # field is the one named, as before (issue 22: 30 Hz odometry).
    fields, values = ("pose.covariance", "twist.covariance"), (obj.pose.covariance, obj.twist.covariance)
    pose_covariance = twist_covariance = None
    if _all_within(values):
        pose_covariance, twist_covariance = (v.reshape(6, 6).copy() for v in values)
    return m.Odometry(
        stamp=stamp,
        frame_id=obj.header.frame_id,
        child_frame_id=obj.child_frame_id,
        position=position,
        orientation=orientation,
        pose_covariance=check.covariance(fields[0], values[0], 6) if pose_covariance is None else pose_covariance,
        linear_velocity=check.vector("twist.twist.linear", obj.twist.twist.linear, VELOCITY_BOUND, "m/s"),
        angular_velocity=check.vector("twist.twist.angular", obj.twist.twist.angular, VELOCITY_BOUND, "rad/s"),
        twist_covariance=check.covariance(fields[1], values[1], 6) if twist_covariance is None else twist_covariance,
    )


def _all_within(covariances: tuple[Any, ...]) -> bool:
    """Whether every one is a float64 array of 36 numbers whose |c| sum within COVARIANCE_BOUND: then each passes
    `Checker.covariance` (see there), which would return it reshaped to 6 x 6."""
    if not all(isinstance(c, np.ndarray) and c.dtype == np.float64 and c.shape == (36,) for c in covariances):
        return False
    return sum(map(abs, np.concatenate(covariances).tolist())) <= COVARIANCE_BOUND


def _tf_message(obj: Any, topic: str | None = None, **_: Any) -> m.TFMessage:
    """One bad transform makes the whole message bad (the reader skips messages, not parts of them)."""
    name = topic or "TFMessage"
    try:  # the fields unnamed first: five f-strings a transform saved while every check passes (issue 22)
        transforms = [_transform(name, t, "") for t in obj.transforms]
    except BadMessage:  # again with each field's name: the same checks in the same order fail the same way
        transforms = [
            _transform(name, t, f"transforms[{i}] ({t.header.frame_id} -> {t.child_frame_id}) ")
            for i, t in enumerate(obj.transforms)
        ]
    return m.TFMessage(transforms=transforms, static=topic == "/tf_static")


def _transform(name: str, t: Any, edge: str) -> m.Transform:
    """One geometry_msgs/TransformStamped checked; `edge` begins the name of each field in an error."""
    check = Checker(name)
    check.stamp_value = stamp = _stamp(check, f"{edge}header.stamp", t.header.stamp)
    return m.Transform(
        stamp=stamp,
        frame_id=t.header.frame_id,
        child_frame_id=t.child_frame_id,
        translation=check.vector(f"{edge}transform.translation", t.transform.translation, POSITION_BOUND, "m"),
        rotation=check.quaternion(f"{edge}transform.rotation", t.transform.rotation),
    )


def _pose_stamped(obj: Any, topic: str | None = None, **_: Any) -> m.PoseStamped:
    check, stamp = _checker(obj, topic, "PoseStamped")
    position, orientation = _checked_pose(check, "pose", obj.pose)
    return m.PoseStamped(stamp=stamp, frame_id=obj.header.frame_id, position=position, orientation=orientation)


def _pose_with_covariance_stamped(obj: Any, topic: str | None = None, **_: Any) -> m.PoseWithCovarianceStamped:
    check, stamp = _checker(obj, topic, "PoseWithCovarianceStamped")
    position, orientation = _checked_pose(check, "pose.pose", obj.pose.pose)
    return m.PoseWithCovarianceStamped(
        stamp=stamp,
        frame_id=obj.header.frame_id,
        position=position,
        orientation=orientation,
        covariance=check.covariance("pose.covariance", obj.pose.covariance, 6),
    )


MAX_RESOLUTION = 1e3  # m / cell


def _occupancy_grid(obj: Any, topic: str | None = None, **_: Any) -> m.OccupancyGridMsg:
    """An empty (0 x 0) grid is a valid message; a backend that needs a map refuses it (grid_message.py)."""
    check, stamp = _checker(obj, topic, "OccupancyGrid")
    info = obj.info
    width = check.integer("info.width", info.width, 0, 2**32 - 1)
    height = check.integer("info.height", info.height, 0, 2**32 - 1)
    resolution = as_float(info.resolution)
    if not (math.isfinite(resolution) and 0.0 < resolution <= MAX_RESOLUTION):
        check.fail("info.resolution", resolution, f"a finite cell size in (0, {MAX_RESOLUTION:g}] m")
    origin_position, origin_orientation = _checked_pose(check, "info.origin", info.origin)
    data = np.frombuffer(memoryview(obj.data), dtype=np.int8) if isinstance(obj.data, bytes) else obj.data
    data = np.asarray(data).astype(np.int8)
    if data.size != width * height:
        check.fail("len(data)", f"{data.size} cells", f"width * height = {width} x {height} = {width * height}")
    return m.OccupancyGridMsg(
        stamp=stamp,
        frame_id=obj.header.frame_id,
        # resolution is float32 in the message: take the shortest decimal that rounds to it, which is
        # what map.yaml said (0.05, not 0.0500000007), so cell edges computed from it match the file.
        resolution=float(np.format_float_positional(np.float32(resolution), unique=True)),
        width=width,
        height=height,
        origin_position=origin_position,
        origin_orientation=origin_orientation,
        data=data.reshape(height, width),
    )


def _twist(obj: Any, topic: str | None = None, log_time: float | None = None, **_: Any) -> m.Twist:
    # geometry_msgs/Twist has no header: the only time it has is when it was logged.
    stamp = float(log_time or 0.0)
    check = Checker(topic or "Twist", stamp)
    return m.Twist(
        stamp=stamp,
        linear=check.vector("linear", obj.linear, VELOCITY_BOUND, "m/s"),
        angular=check.vector("angular", obj.angular, VELOCITY_BOUND, "rad/s"),
    )


def _vec_raw(v: Any) -> np.ndarray:
    return as_floats(floats_of(v, "xyz"))


def _quat_raw(q: Any) -> np.ndarray:
    return as_floats(floats_of(q, "xyzw"))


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


_CONVERTERS: dict[str, Callable[..., Any]] = {}  # ros_type as given -> its converter


def is_supported(ros_type: str) -> bool:
    return normalize_ros_type(ros_type) in FROM_ROS


def from_ros(ros_type: str, obj: Any, topic: str | None = None, log_time: float | None = None) -> Any:
    """A decoded ROS message -> its `prism_loc.messages` dataclass.

    `topic` decides TFMessage.static (/tf_static) and names the topic in errors; `log_time` (s) is the
    stamp of a Twist, which has no header, and what a stamp may not lead by more than a minute (`check_stamp_lead`).
    """
    convert = _CONVERTERS.get(ros_type)
    if convert is None:
        convert = FROM_ROS.get(normalize_ros_type(ros_type))
        if convert is not None:
            _CONVERTERS[ros_type] = convert  # a log has a handful of types: normalised once each (issue 22)
    if convert is None:
        raise UserError(f"topic {topic or '?'}: type {ros_type} is not supported (supported: {', '.join(FROM_ROS)})")
    msg = convert(obj, topic=topic, log_time=log_time)
    if log_time is not None:
        check_stamp_lead(msg, topic, log_time)
    return msg

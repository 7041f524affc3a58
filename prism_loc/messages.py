"""Plain-array forms of the ROS messages prism_loc reads and writes.

Conventions, everywhere in prism_loc:
- `stamp` is the header stamp in seconds (float64) since the epoch of the log's clock.
- Quaternions are (x, y, z, w), as in ROS messages.
- Covariances are row-major as in the message, reshaped to square arrays.
- Frames follow REP-105: map -> odom -> base_link -> sensor.
A LaserScan's stamp is the time of its first beam (`angle_min`); beam i was taken at
`stamp + i * time_increment`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LaserScan:
    stamp: float
    frame_id: str
    angle_min: float  # rad
    angle_max: float  # rad
    angle_increment: float  # rad
    time_increment: float  # s between beams
    scan_time: float  # s between scans
    range_min: float  # m
    range_max: float  # m
    ranges: np.ndarray  # (B,) float32, m; NaN / inf as recorded
    intensities: np.ndarray  # (B,) or (0,) float32

    @property
    def angles(self) -> np.ndarray:
        """(B,) beam angles in the sensor frame, rad."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def valid_mask(self) -> np.ndarray:
        """(B,) True for finite returns in [range_min, range_max)."""
        r = self.ranges
        return np.isfinite(r) & (r >= self.range_min) & (r < self.range_max)


@dataclass
class PointCloud:
    stamp: float
    frame_id: str
    xyz: np.ndarray  # (M, 3) float32, m, in frame_id; NaN points dropped
    intensity: np.ndarray | None = None  # (M,) float32
    time: np.ndarray | None = None  # (M,) float64, s relative to stamp (per-point time field)
    dropped_zero: int = 0  # points at exactly (0, 0, 0) ("no return" for ouster-ros) left out of xyz
    dropped_nonfinite: int = 0  # points with a NaN / inf x, y or z left out of xyz


@dataclass
class Imu:
    stamp: float
    frame_id: str
    orientation: np.ndarray  # (4,) xyzw
    angular_velocity: np.ndarray  # (3,) rad/s
    linear_acceleration: np.ndarray  # (3,) m/s^2
    orientation_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # [0,0] = -1: no orientation
    angular_velocity_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    linear_acceleration_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


@dataclass
class NavSatFix:
    stamp: float
    frame_id: str
    latitude: float  # deg
    longitude: float  # deg
    altitude: float  # m
    status: int  # -1 no fix, 0 fix, 1 SBAS, 2 GBAS (RTK)
    service: int
    position_covariance: np.ndarray  # (3, 3) m^2, ENU
    position_covariance_type: int  # 0 unknown, 1 approximated, 2 diagonal known, 3 known


@dataclass
class Odometry:
    stamp: float
    frame_id: str  # e.g. odom
    child_frame_id: str  # e.g. base_link
    position: np.ndarray  # (3,) m
    orientation: np.ndarray  # (4,) xyzw
    pose_covariance: np.ndarray  # (6, 6)
    linear_velocity: np.ndarray  # (3,) m/s in child_frame_id
    angular_velocity: np.ndarray  # (3,) rad/s in child_frame_id
    twist_covariance: np.ndarray  # (6, 6)


@dataclass
class Transform:
    """One geometry_msgs/TransformStamped: pose of `child_frame_id` in `frame_id`."""

    stamp: float
    frame_id: str  # parent
    child_frame_id: str
    translation: np.ndarray  # (3,) m
    rotation: np.ndarray  # (4,) xyzw


@dataclass
class TFMessage:
    transforms: list[Transform]
    static: bool  # True when read from /tf_static


@dataclass
class PoseStamped:
    stamp: float
    frame_id: str
    position: np.ndarray  # (3,) m
    orientation: np.ndarray  # (4,) xyzw


@dataclass
class PoseWithCovarianceStamped:
    stamp: float
    frame_id: str
    position: np.ndarray  # (3,) m
    orientation: np.ndarray  # (4,) xyzw
    covariance: np.ndarray  # (6, 6): x, y, z, roll, pitch, yaw


@dataclass
class OccupancyGridMsg:
    """nav_msgs/OccupancyGrid: `data` row 0 is at the origin (bottom of the map image)."""

    stamp: float
    frame_id: str
    resolution: float  # m / cell
    width: int
    height: int
    origin_position: np.ndarray  # (3,)
    origin_orientation: np.ndarray  # (4,) xyzw
    data: np.ndarray  # (height, width) int8 in {-1, 0..100}


@dataclass
class Twist:
    """geometry_msgs/Twist (e.g. /cmd_vel), carried with the log time since it has no header."""

    stamp: float
    linear: np.ndarray  # (3,)
    angular: np.ndarray  # (3,)


# ROS type name -> dataclass, for the readers and the writer.
ROS_TYPES: dict[str, type] = {
    "sensor_msgs/msg/LaserScan": LaserScan,
    "sensor_msgs/msg/PointCloud2": PointCloud,
    "sensor_msgs/msg/Imu": Imu,
    "sensor_msgs/msg/NavSatFix": NavSatFix,
    "nav_msgs/msg/Odometry": Odometry,
    "tf2_msgs/msg/TFMessage": TFMessage,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
    "nav_msgs/msg/OccupancyGrid": OccupancyGridMsg,
    "geometry_msgs/msg/Twist": Twist,
}

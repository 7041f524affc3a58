"""fusion3d's frames: the IMU mount and the GNSS antenna in base_link (from TF, else the parameters), the lever arms in
the IMU body the filter runs in, base_link's pose composed from the IMU state, and map -> odom from TF.

A mount is (t_bi (3,) m, q_bi (4,) x y z w): the IMU in base_link, base_link <- imu.
"""

from __future__ import annotations

import numpy as np

from prism_loc.fusion3d.eskf import DP, DTH, ERROR_DIM, Eskf
from prism_loc.fusion3d.measurements import body_pose_of
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import rotation_matrix, skew
from prism_loc.geometry import compose, inverse, quaternion_conjugate, quaternion_from_rpy, quaternion_rotate
from prism_loc.tf_buffer import TfBuffer, TransformError

Mount = tuple[np.ndarray, np.ndarray]


def imu_mount(tf: TfBuffer, p: Fusion3dParams, frame: str | None) -> Mount:
    """(t, q) base_link <- imu: from TF (imu_frame_id, else the message's `frame`) when the log has it, else the
    imu_mount_* parameters."""
    frame = p.imu_frame_id or frame
    if frame:
        try:
            return tf.lookup(p.base_frame_id, frame, None)
        except TransformError:
            pass
    rotation = quaternion_from_rpy(p.imu_mount_roll, p.imu_mount_pitch, p.imu_mount_yaw)
    return np.array([p.imu_mount_x, p.imu_mount_y, p.imu_mount_z]), rotation


def antenna_in_base(tf: TfBuffer, p: Fusion3dParams, frame: str) -> np.ndarray:
    """The antenna (3,) m in base_link: TF base_link <- antenna `frame`, else the gnss_antenna_* parameters."""
    if frame:
        try:
            return tf.lookup(p.base_frame_id, frame, None)[0]
        except TransformError:
            pass
    return np.array([p.gnss_antenna_x, p.gnss_antenna_y, p.gnss_antenna_z])


def lever_arm_in_imu(point_in_base: np.ndarray, mount: Mount) -> np.ndarray:
    """A point of base_link (3,) m in the IMU body, e.g. the antenna's lever arm: R_bi^T (l_base - t_bi)."""
    t_bi, q_bi = mount
    return quaternion_rotate(quaternion_conjugate(q_bi), point_in_base - t_bi)


_LAST_INVERSE: list[tuple[Mount, Mount]] = []  # [(mount, its base_in_imu)]: a run's mount is fixed once it starts


def base_in_imu(mount: Mount) -> Mount:
    """(t_ib, q_ib): base_link in the IMU frame, the inverse of the mount; read-only arrays, kept for the last mount
    asked about (the filter asks at every update and map -> odom, ~4 times a scan: 2.5 % of the 60 s drive's
    replay, issue 22). A copied run (a snapshot) has its own mount object and gets its own inverse."""
    if _LAST_INVERSE and _LAST_INVERSE[0][0] is mount:
        return _LAST_INVERSE[0][1]
    t_bi, q_bi = mount
    q_ib = quaternion_conjugate(q_bi)
    t_ib = -quaternion_rotate(q_ib, t_bi)
    t_ib.flags.writeable = q_ib.flags.writeable = False
    _LAST_INVERSE[:] = [(mount, (t_ib, q_ib))]
    return t_ib, q_ib


def base_position_orientation(filt: Eskf, mount: Mount) -> tuple[np.ndarray, np.ndarray]:
    """base_link's (position (3,), orientation (4,)) as `base_pose` gives them, without the covariance (its
    (6, 15) x (15, 15) product is most of base_pose's cost, and map -> odom after every update needs no covariance)."""
    t_ib, q_ib = base_in_imu(mount)
    return body_pose_of(filt.x, t_ib, q_ib)


def base_pose(filt: Eskf, mount: Mount) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """base_link's (position (3,), orientation (4,), (6, 6) ROS-order covariance) from the IMU state and the mount.

    p_b = p + R t_ib, q_b = q q_ib with (t_ib, q_ib) the base in the IMU; dp_b = dp - R [t_ib]x dtheta and the
    world-axes rotation error R dtheta (q Exp(dtheta) = Exp(R dtheta) q, Solà eq. 186).
    """
    t_ib, q_ib = base_in_imu(mount)
    position, orientation = body_pose_of(filt.x, t_ib, q_ib)
    rot = rotation_matrix(filt.x.q)
    j = np.zeros((6, ERROR_DIM))
    j[0:3, DP] = np.eye(3)
    j[0:3, DTH] = -rot @ skew(t_ib)
    j[3:6, DTH] = rot
    cov = j @ filt.P @ j.T
    return position, orientation, 0.5 * (cov + cov.T)


def map_to_odom(
    tf: TfBuffer, odom_frame: str, base_frame: str, stamp: float | None, position: np.ndarray, yaw: float
) -> np.ndarray | None:
    """map -> odom (x y yaw) so that map -> odom -> base is the estimate (position (3,) m, yaw rad); None without an
    odom -> base_link TF at `stamp` (map -> base_link is then the reported pose, with map_to_base_fallback)."""
    try:
        odom_base = tf.lookup_pose2d(odom_frame, base_frame, stamp)
    except TransformError:
        return None
    return compose(np.array([position[0], position[1], yaw]), inverse(odom_base))

"""Scan deskewing: every beam seen from the base pose at the scan's stamp, not from where the robot was.

A LaserScan's stamp is its first beam; beam i is taken at stamp + i * time_increment (prism_loc/messages.py).
nav2_amcl scores every beam from the pose at the stamp, so a robot turning at 0.5 rad/s with a 10 Hz lidar bends
its own scan by up to 0.05 rad and the fit lands near the mid-scan heading. We move each endpoint into the base
frame at the stamp with the odometry's recent velocity, held constant over the scan (first order in the beam's
time offset: at 0.5 m/s and 0.5 rad/s the neglected term is below 1 mm over 0.1 s).

The velocity comes from TF (odom -> base) over the `window` before the newest sample at or before the stamp, so
it needs no odometry from after the scan's first beam (which a replay in stamp order has not delivered yet).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from prism_loc.geometry import between, inverse
from prism_loc.laser2d.scan import ScanBeams
from prism_loc.messages import LaserScan
from prism_loc.numba_switch import NumbaSwitch
from prism_loc.tf_buffer import TfBuffer, TransformError

_switch = NumbaSwitch("prism_loc.laser2d.beams_numba")

VELOCITY_WINDOW = 0.1  # s of odometry the velocity is averaged over
# A sweep (first to last beam, (B - 1) * |time_increment|) longer than this, or than SWEEP_OVER_SCAN_TIME x scan_time
# when scan_time is given, is not a lidar's: its time_increment is treated as 0 (no deskewing) and the update warns.
MAX_SWEEP = 1.0  # s; 2D lidars turn at 5-40 Hz
SWEEP_OVER_SCAN_TIME = 2.0  # real drivers: the Olin RPLIDAR sweeps 1.00 scan_time, the simulator 0.999


def usable_time_increment(scan: LaserScan) -> tuple[float, str]:
    """(time_increment to deskew with, why the scan's own was refused or ""): 0 when its sweep is absurd."""
    sweep = abs(scan.time_increment) * max(len(scan.ranges) - 1, 0)
    limit = MAX_SWEEP if scan.scan_time <= 0.0 else min(MAX_SWEEP, SWEEP_OVER_SCAN_TIME * scan.scan_time)
    if sweep <= limit:
        return scan.time_increment, ""
    bound = f"{MAX_SWEEP:g} s" if limit == MAX_SWEEP else f"{SWEEP_OVER_SCAN_TIME:g} x scan_time {scan.scan_time:g} s"
    return 0.0, (
        f"time_increment {scan.time_increment:g} s x {len(scan.ranges) - 1} beams = {sweep:g} s sweep exceeds "
        f"{bound}: treated as 0, the scan is not deskewed"
    )


def base_velocity(
    tf: TfBuffer,
    odom_frame: str,
    base_frame: str,
    stamp: float,
    tolerance: float,
    window: float = VELOCITY_WINDOW,
    at_stamp: np.ndarray | None = None,
) -> np.ndarray | None:
    """(3,) vx, vy (m/s, base frame) and yaw rate (rad/s) just before `stamp`; None without enough odometry.

    `at_stamp`: the caller's own lookup_pose2d(odom_frame, base_frame, stamp, tolerance), reused when the window
    ends at the stamp (the same lookup: one of the three TF lookups a scan costs, issue 22).
    """
    span = tf.span(odom_frame, base_frame)
    end = stamp if span is None else min(stamp, span[1])
    try:
        before = tf.lookup_pose2d(odom_frame, base_frame, end - window, 0.0)
        if at_stamp is not None and end == stamp:
            after = at_stamp
        else:
            after = tf.lookup_pose2d(odom_frame, base_frame, end, tolerance)
    except TransformError:
        return None
    return between(before, after) / window


def deskew_beams(beams: ScanBeams, laser_pose: np.ndarray, velocity: np.ndarray, time_increment: float) -> ScanBeams:
    """The beams as seen from the laser at the scan's stamp, given the base's velocity (3,) during the scan: the
    arithmetic by one numba pass (`beams_numba`, the same bytes) where it imports, else `deskew_beams_numpy`."""
    # np.any(velocity) on the Python floats (NaN counts as motion, as there): 5 us a scan less (issue 22)
    moving = any(v != 0.0 for v in np.asarray(velocity, dtype=float).tolist())
    if beams.indices is None or len(beams.indices) == 0 or not moving or time_increment == 0.0:
        return beams
    kernels = _switch.kernels()
    if kernels is None:
        return deskew_beams_numpy(beams, laser_pose, velocity, time_increment)
    offsets = beams.indices * time_increment  # (B,) s after the stamp
    myaw = velocity[2] * offsets
    laser_pose = np.asarray(laser_pose, dtype=float)
    back = inverse(laser_pose)
    x, y = kernels.deskewed_xy(
        np.ascontiguousarray(beams.ranges, dtype=np.float64),
        np.cos(beams.bearings),
        np.sin(beams.bearings),
        velocity[0] * offsets,
        velocity[1] * offsets,
        np.cos(myaw),
        np.sin(myaw),
        laser_pose,
        np.cos(laser_pose[2]),
        np.sin(laser_pose[2]),
        back,
        np.cos(back[2]),
        np.sin(back[2]),
    )
    return replace(beams, ranges=np.hypot(x, y), bearings=np.arctan2(y, x))


def deskew_beams_numpy(
    beams: ScanBeams, laser_pose: np.ndarray, velocity: np.ndarray, time_increment: float
) -> ScanBeams:
    """The numpy reference of `deskew_beams` (for moving beams with a time increment)."""
    offsets = beams.indices * time_increment  # (B,) s after the stamp
    # laser (+) endpoint -> motion (+) that -> inverse(laser) (+) that, as geometry.compose computes x and y, term
    # by term in its order (the same bits); the headings compose discards are not computed (issue 22).
    px, py = beams.ranges * np.cos(beams.bearings), beams.ranges * np.sin(beams.bearings)  # ScanBeams.points
    c, s = np.cos(laser_pose[2]), np.sin(laser_pose[2])
    bx = laser_pose[0] + c * px - s * py  # each endpoint in the base frame at its beam's time
    by = laser_pose[1] + s * px + c * py
    # the base pose at the beam's time, in the base frame at the stamp
    mx, my, myaw = velocity[0] * offsets, velocity[1] * offsets, velocity[2] * offsets
    c, s = np.cos(myaw), np.sin(myaw)
    ex = mx + c * bx - s * by
    ey = my + s * bx + c * by
    back = inverse(laser_pose)
    c, s = np.cos(back[2]), np.sin(back[2])
    x = back[0] + c * ex - s * ey
    y = back[1] + s * ex + c * ey
    return replace(beams, ranges=np.hypot(x, y), bearings=np.arctan2(y, x))

"""A LaserScan into what laser2d weighs and draws: the beams an update uses
(selected, mirrored for an upside-down laser, deskewed with the base's velocity), the status after an update, and
the raw scan's endpoints in the odom frame before any pose."""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import compose, transform_points
from prism_loc.laser2d.deskew import base_velocity, deskew_beams, usable_time_increment
from prism_loc.laser2d.filter_state import Laser2dFilter
from prism_loc.laser2d.map_checks import coverage_problem, outside_fraction, pose_problem
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.laser2d.scan import ScanBeams, laser_mount, select_beams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan
from prism_loc.tf_buffer import TfBuffer, TransformError

LEVELS = ("OK", "WARN", "ERROR")  # in rising severity


def scan_beams(
    tf: TfBuffer,
    p: Laser2dParams,
    scan: LaserScan,
    count: int,
    keep_max_range: bool,
    base: str,
    mount: np.ndarray,
    mirrored: bool,
    odom_pose: np.ndarray,
) -> ScanBeams:
    """`count` valid beams of the scan, in the laser frame (at `mount` in the base), mirrored and deskewed as
    configured; `odom_pose` odom -> base at the scan's stamp (looked up once per scan)."""
    beams = select_beams(scan, count, p.laser_min_range, p.laser_max_range, keep_max_range)
    if mirrored:  # an upside-down laser sweeps the other way (nav2 turns angle_min / increment into the base)
        beams.bearings = -beams.bearings
    time_increment, _ = usable_time_increment(scan)  # 0 for an absurd one: see update_diagnosis
    if p.deskew_scan and time_increment != 0.0:
        velocity = base_velocity(tf, p.odom_frame_id, base, scan.stamp, p.transform_tolerance, at_stamp=odom_pose)
        if velocity is not None:
            beams = deskew_beams(beams, mount, velocity, time_increment)
    return beams


def raw_scan(tf: TfBuffer, p: Laser2dParams, base: str, scan: LaserScan) -> np.ndarray | None:
    """The scan's endpoints in the odom frame (None without its TF): drawn with map = odom before any pose, as
    RViz does with no map -> odom, so the user sees the walls the robot sees and where to click the pose."""
    try:
        odom_pose = tf.lookup_pose2d(p.odom_frame_id, base, scan.stamp, p.transform_tolerance)
        mount, mirrored = laser_mount(tf, base, scan.frame_id, scan.stamp, p.transform_tolerance)
    except TransformError:
        return None
    beams = scan_beams(tf, p, scan, len(scan.ranges), False, base, mount, mirrored, odom_pose)
    return transform_points(compose(odom_pose, mount), beams.points())


def update_diagnosis(f: Laser2dFilter, grid: OccupancyGrid, scan: LaserScan, base_warning: str) -> tuple[str, str]:
    """(level, message) after an update: "tracking", or every way the update is suspect, the worst level first.
    Sets f.counters["outside_map_fraction"] of the update's endpoints."""
    problems = [("WARN", base_warning)] if base_warning else []
    _, skew = usable_time_increment(scan)
    if skew:
        problems.append(("WARN", f"scan at {scan.stamp:.3f} s: {skew}"))
    where = pose_problem(grid, f.pose)
    if where and "outside" in where:  # unknown or occupied space can be a map's flaw, not the estimate's
        problems.append(("WARN", f"estimate {where}"))
    f.counters["outside_map_fraction"] = fraction = outside_fraction(grid, f.scan_points)
    coverage = coverage_problem(grid, fraction)
    if coverage[1]:
        problems.append(coverage)
    if not problems:
        return "OK", "tracking"
    problems.sort(key=lambda item: -LEVELS.index(item[0]))
    return problems[0][0], "; ".join(text for _, text in problems)

"""fusion3d's outputs assembled from its `Run`: the EstimatorState (base_link's pose and twist, the status level
and message, the diagnostics values, the series), the drawables, an UpdateResult, and the values of the
`prism_loc_fusion: fusion` status. Reads the run; changes nothing (the caller propagates the pending IMU first)."""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.backend import PLANAR_ROWS, EstimatorState, UpdateResult
from prism_loc.fusion3d.frames import base_pose, base_position_orientation, map_to_odom
from prism_loc.fusion3d.ndt_correction import NdtCorrector
from prism_loc.fusion3d.output import base_twist
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.run import Run
from prism_loc.fusion3d.status import filter_diagnostics, fusion_values, tracking_status
from prism_loc.geometry import rpy_from_quaternion
from prism_loc.ndt.voxel_map import ellipsoids_near
from prism_loc.tf_buffer import TfBuffer

_PLANAR_BLOCK = np.ix_(PLANAR_ROWS, PLANAR_ROWS)  # x, y, yaw rows and columns of a (6, 6): a copy when indexed


def estimator_state(
    r: Run,
    p: Fusion3dParams,
    tf: TfBuffer,
    ndt: NdtCorrector | None,
    raw: dict[str, Any] | None,
    drawn: bool = True,
) -> EstimatorState:
    """The state of a propagated run (`raw`: the raw cloud drawn before the start); without the drawables and
    series (empty) unless `drawn` (the status reads neither)."""
    diagnostics: dict[str, Any] = dict(r.counters)
    drawables = run_drawables(r, ndt, raw) if drawn else {}
    series = r.record.series() if drawn else {}
    diagnostics["datum_source"] = r.datum_source
    if r.filter is None:
        waiting = r.initializer.waiting_for() if r.initializer is not None else "waiting for IMU samples"
        diagnostics.update(values_of(r, p, 0.0, False))
        diagnostics["waiting_for"] = waiting  # never OK while waiting: no pose is published yet
        return EstimatorState(
            stamp=r.stamp,
            initialized=False,
            level="ERROR" if r.datum_error else "WARN",
            message=r.datum_error or waiting,
            diagnostics=diagnostics,
            drawables=drawables,
            series=series,
        )
    position, orientation, cov6 = base_pose(r.filter, r.mount)
    yaw = float(rpy_from_quaternion(orientation)[2])
    to_odom = map_to_odom_at(r, p, tf, position, yaw)
    values = values_of(r, p, float(np.trace(cov6[:3, :3])), to_odom is not None)
    last = r.message or f"tracking (yaw from {r.yaw_source})"
    level, message = tracking_status(r.level, last, to_odom is not None, values, p)
    inconsistent = r.refusals.warning(r.stamp)
    if inconsistent and level != "ERROR":
        level, message = "WARN", inconsistent
    if r.datum_error:
        level, message = "ERROR", r.datum_error
    diagnostics.update(values)
    diagnostics.update(r.refusals.values(r.stamp))
    diagnostics["inconsistent"] = float(bool(inconsistent))
    diagnostics["started_moving"] = float(r.started_moving)
    diagnostics.update(filter_diagnostics(r.filter, cov6))
    gyro_var = p.gyro_noise_density**2 * max(values["imu_rate_hz"], 1.0)
    twist, twist_cov = base_twist(r.filter, r.imu_sample[1], r.mount, gyro_var)
    return EstimatorState(
        stamp=r.stamp,
        initialized=True,
        pose=np.array([position[0], position[1], yaw]),
        covariance=cov6[_PLANAR_BLOCK],
        position=position,
        orientation=orientation,
        pose_covariance=cov6,
        twist=twist,
        twist_covariance=twist_cov,
        map_to_odom=to_odom,
        level=level,
        message=message,
        diagnostics=diagnostics,
        drawables=drawables,
        series=series,
    )


def fusion_status_values(r: Run, p: Fusion3dParams, tf: TfBuffer) -> dict[str, Any]:
    """The values of the `prism_loc_fusion: fusion` status of a propagated run."""
    if r.filter is None:
        return values_of(r, p, 0.0, False)
    position, orientation, cov6 = base_pose(r.filter, r.mount)
    odom = map_to_odom_at(r, p, tf, position, float(rpy_from_quaternion(orientation)[2])) is not None
    return values_of(r, p, float(np.trace(cov6[:3, :3])), odom)


def values_of(r: Run, p: Fusion3dParams, position_trace: float, odom: bool) -> dict[str, Any]:
    """status.fusion_values with base_link's position variance trace (m^2) and whether map -> odom is known, which
    estimator_state has at hand (computed again they were a third of its time, called after every update)."""
    since = r.record.seconds_since(r.stamp)
    return fusion_values(r.counters, r.imu_stamps, since, position_trace, odom, r.yaw_source, p)


def update_result(r: Run, stamp: float, update_ms: float) -> UpdateResult:
    position, orientation, cov6 = base_pose(r.filter, r.mount)
    yaw = float(rpy_from_quaternion(orientation)[2])
    return UpdateResult(
        stamp,
        np.array([position[0], position[1], yaw]),
        cov6[_PLANAR_BLOCK],
        particle_count=0,
        ess=0.0,
        update_ms=update_ms,
        position=position,
        orientation=orientation,
        pose_covariance=cov6,
    )


def run_drawables(r: Run, ndt: NdtCorrector | None, raw: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if r.cloud is not None and ndt is not None:  # r.cloud is set by a registration, so with an NdtCorrector
        transform, points = r.cloud["transform"], r.cloud["base_points"]
        values = ndt.point_values(transform, points)
        out["cloud"] = {
            "points": (points @ transform[:3, :3].T + transform[:3, 3]).astype(np.float32),
            "values": values,
        }
    if ndt is not None and r.filter is not None:  # the voxels the scans register against, as ndt3d draws
        out["ellipsoids"] = ellipsoids_near(ndt.ndt_map, r.filter.x.p)
    out.update(r.record.gnss_drawables())  # the recent fixes as markers, the track through all of them
    if r.filter is None and raw is not None:
        out["raw_cloud"] = dict(raw)  # new arrays per cloud, never changed
    return out


def map_to_odom_of(r: Run, p: Fusion3dParams, tf: TfBuffer) -> np.ndarray | None:
    """`estimator_state(...).map_to_odom` alone: None before the filter starts or without the odom TF."""
    if r.filter is None:
        return None
    position, orientation = base_position_orientation(r.filter, r.mount)
    return map_to_odom_at(r, p, tf, position, float(rpy_from_quaternion(orientation)[2]))


def map_to_odom_at(r: Run, p: Fusion3dParams, tf: TfBuffer, position: np.ndarray, yaw: float) -> np.ndarray | None:
    """map -> odom (frames.map_to_odom) at the filter's time; None without the odom -> base_link TF."""
    return map_to_odom(tf, p.odom_frame_id, p.base_frame_id, r.stamp, position, yaw)

"""ndt3d's outputs assembled from its filter state: the EstimatorState (copies of the estimate, the particles, the
diagnostics with the input rate and the seconds since the last input and update) and the drawables (the ground
field, the scored cloud, the NDT voxels around the estimate, the raw cloud before a pose), and an UpdateResult."""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt.voxel_map import ellipsoids_near
from prism_loc.ndt3d.filter_state import Ndt3dFilter
from prism_loc.ndt3d.ground import GroundGrid


def estimator_state(
    f: Ndt3dFilter, ndt_map: NdtVoxelMap, ground: GroundGrid, tf_rejected: int, raw: dict[str, Any] | None
) -> EstimatorState:
    """The state of `f` (`tf_rejected`: the TF buffer's rejected count; `raw`: the raw cloud drawn before a pose)."""
    c = f.counters
    cov = f.covariance
    nan = float("nan")
    diagnostics = dict(c)
    stamps = list(f.cloud_stamps)
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    diagnostics.update(
        particles=0 if f.particles is None else len(f.particles),
        covariance_trace_xy=nan if cov is None else float(cov[0, 0] + cov[1, 1]),
        covariance_yaw=nan if cov is None else float(cov[2, 2]),
        input_rate_hz=(len(stamps) - 1) / span if span > 0.0 else nan,
        seconds_since_last_input=f.clock - stamps[-1] if stamps else nan,
        seconds_since_last_update=f.clock - c["last_update_stamp"],
        w_slow=f.recovery.w_slow,
        w_fast=f.recovery.w_fast,
        ndt_voxels=len(ndt_map),
        tf_rejected=tf_rejected,
    )
    message = f.message
    if c["updates"] == 0:
        built = f"ndt3d: NDT map built ({len(ndt_map)} voxels)"
        message = f"{built}; {message}" if message else built
    # the surface particles stand on (the studio's click-to-seed lands on it); holes hold their filled heights
    drawables: dict[str, Any] = {
        "ground": {"origin": ground.origin.copy(), "cell": ground.cell_size, "heights": ground.height.copy()}
    }
    if f.cloud is not None:
        drawables["cloud"] = {k: v.copy() for k, v in f.cloud.items()}
    if f.position is not None:
        drawables["ellipsoids"] = ellipsoids_near(ndt_map, f.position)
    if f.particles is None and raw is not None:
        drawables["raw_cloud"] = dict(raw)  # new arrays per cloud, never changed
    return EstimatorState(
        stamp=f.stamp,
        initialized=f.particles is not None,
        pose=_copied(f.pose),
        covariance=_copied(cov),
        position=_copied(f.position),
        orientation=_copied(f.orientation),
        pose_covariance=_copied(f.pose_covariance),
        map_to_odom=_copied(f.map_to_odom),
        particles=_copied(f.particles),
        weights=_copied(f.weights),
        scan_points=None,
        level=f.level,
        message=message,
        diagnostics=diagnostics,
        drawables=drawables,
    )


def update_result(f: Ndt3dFilter, stamp: float, ess: float, update_ms: float) -> UpdateResult:
    """What one update returns: copies of the estimate, the particle count and the effective sample size."""
    return UpdateResult(
        stamp,
        f.pose.copy(),
        f.covariance.copy(),
        len(f.particles),
        ess,
        update_ms,
        position=f.position.copy(),
        orientation=f.orientation.copy(),
        pose_covariance=f.pose_covariance.copy(),
    )


def _copied(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else a.copy()

"""What fusion3d says about itself: its counters, the values of the `prism_loc_fusion: fusion` status
(prism_loc.diagnostics.FUSION_VALUE_KEYS, in that order), a running filter's own numbers and its level and message.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from prism_loc.diagnostics import FUSION_VALUE_KEYS
from prism_loc.fusion3d.eskf import Eskf
from prism_loc.fusion3d.params import Fusion3dParams

COUNTERS = (
    "imu_samples",
    "imu_out_of_order",
    "imu_gaps",
    "gnss_fixes",
    "gnss_refused",
    "gnss_rejected",
    "gnss_fused",
    "gnss_before_imu",
    "gnss_lockout_resets",
    "gnss_far_from_datum",
    "clouds",
    "clouds_without_map",
    "cloud_tf_failures",
    "ndt_empty",
    "ndt_registrations",
    "ndt_registrations_before_start",
    "ndt_not_converged",
    "ndt_low_score",
    "ndt_rejected",
    "ndt_fused",
    "ndt_lockout_resets",
    "ndt_score_per_point",
    "yaw_sweeps_failed",
    "initial_poses_ignored",
    "reseeds",
    "update_ms",
)


def imu_rate_hz(stamps: Sequence[float]) -> float:
    """Samples per second over the recent IMU `stamps` (s, rising); 0 with fewer than two."""
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 1 and stamps[-1] > stamps[0] else 0.0
    return float(rate)


def fusion_values(
    counters: dict[str, float],
    imu_stamps: Sequence[float],
    seconds_since: dict[str, float],
    position_trace: float,
    odom_tf: bool,
    yaw_source: str,
    p: Fusion3dParams,
) -> dict[str, Any]:
    """The values of the fusion status. `seconds_since` ("gnss", "ndt"): s since each source's last fused correction;
    `position_trace` m^2: of base_link's position covariance (0 before the start); `odom_tf`: an odom -> base_link TF
    is there, so map -> odom is published (else map -> base_link, with map_to_base_fallback)."""
    values = {
        "imu_rate_hz": imu_rate_hz(imu_stamps),
        "imu_gaps_total": float(counters["imu_gaps"]),
        "seconds_since_ndt_correction": seconds_since["ndt"],
        "seconds_since_gnss_correction": seconds_since["gnss"],
        "ndt_rejected_total": float(counters["ndt_rejected"]),
        "gnss_rejected_total": float(counters["gnss_rejected"]),
        "covariance_trace_position": position_trace,
        "tf_child_frame": p.odom_frame_id if odom_tf else p.base_frame_id,
        "map_to_base_fallback_active": float(not odom_tf and p.map_to_base_fallback),
        "yaw_source": yaw_source,
    }
    return {key: values[key] for key in FUSION_VALUE_KEYS}


def tracking_status(level: str, message: str, odom_tf: bool, values: dict[str, Any], p: Fusion3dParams) -> tuple:
    """(level, message) of a running filter from its last ones: a warning without the odom -> base_link TF and
    map_to_base_fallback, and one (an error stays an error) after correction_timeout s without any correction."""
    if not odom_tf and not p.map_to_base_fallback:
        level = "WARN"
        message = f"no {p.odom_frame_id} -> {p.base_frame_id} TF and map_to_base_fallback off"
    quiet = min(values["seconds_since_ndt_correction"], values["seconds_since_gnss_correction"])
    if quiet > p.correction_timeout:
        level = "ERROR" if level == "ERROR" else "WARN"
        message = (
            f"no GNSS or NDT correction for {quiet:.1f} s (> correction_timeout): dead reckoning on the IMU, "
            f"the covariance grows (position trace {values['covariance_trace_position']:.3f} m^2)"
        )
    return level, message


def filter_diagnostics(filt: Eskf, pose_covariance: np.ndarray) -> dict[str, float]:
    """A running filter's numbers: its gate rejections, base_link's x y covariance trace (m^2) and yaw variance
    (rad^2) from `pose_covariance` (6, 6) ROS order, and the norms of its IMU biases (m/s^2, rad/s)."""
    return {
        "gate_rejected": float(filt.rejected),
        "cov_trace_xy": float(pose_covariance[0, 0] + pose_covariance[1, 1]),
        "yaw_var": float(pose_covariance[5, 5]),
        "accel_bias_norm": float(np.linalg.norm(filt.x.accel_bias)),
        "gyro_bias_norm": float(np.linalg.norm(filt.x.gyro_bias)),
    }

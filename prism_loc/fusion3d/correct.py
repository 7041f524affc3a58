"""The two correction paths into a running fusion3d filter, over its `Run`: a NavSatFix screened (datum, status,
distance from the datum: gnss.py) and fused as the antenna's point, a cloud registered from the predicted pose and
fused as base_link's 6-DoF pose; both through the chi-square gate with its lock-out guard (gated_update.py),
counted, recorded for the plots (corrections.py) and in the refusal window (refusals.py)."""

from __future__ import annotations

import numpy as np

from prism_loc.fusion3d.frames import base_in_imu, base_position_orientation
from prism_loc.fusion3d.gated_update import gated_update, refusal_message
from prism_loc.fusion3d.gnss import Datum, GnssPosition, convert_fix, datum_distance_refusal, datum_unset
from prism_loc.fusion3d.measurements import Measurement, point_measurement, pose_measurement
from prism_loc.fusion3d.ndt_correction import (
    MIN_SCAN_POINTS,
    NdtCorrector,
    ScanSettings,
    deskew_covariance,
    prepare_scan,
    sweep_time,
)
from prism_loc.fusion3d.output import base_twist, base_twist_only
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.run import Run
from prism_loc.fusion3d.seeding import prior_variance
from prism_loc.fusion3d.status import imu_rate_hz
from prism_loc.geometry import quaternion_to_matrix
from prism_loc.messages import NavSatFix, PointCloud


def usable_fix(r: Run, p: Fusion3dParams, msg: NavSatFix) -> GnssPosition | None:
    """The fix in ENU around the datum (the first good fix sets it with datum_from_first_fix), or None, counted as
    refused: no datum, a bad status or value, or too far from the datum (r.datum_error, an ERROR in state())."""
    if r.datum is None:  # datum_from_first_fix, and this is the first fix
        if np.all(np.isfinite([msg.latitude, msg.longitude, msg.altitude])) and msg.status >= p.gnss_min_status:
            r.datum = Datum(float(msg.latitude), float(msg.longitude), float(msg.altitude))
    if r.datum is None:
        r.counters["gnss_refused"] += 1
        return None
    out = convert_fix(msg, r.datum, p.gnss_min_status, p.gnss_fallback_horizontal_std, p.gnss_fallback_vertical_std)
    if out.fix is None:
        r.counters["gnss_refused"] += 1
        r.level, r.message = "WARN", out.refusal
        return None
    unset = r.datum_source == "parameters" and datum_unset(p.datum_latitude, p.datum_longitude)
    r.datum_error = datum_distance_refusal(out.fix, r.datum, p.gnss_max_datum_distance, unset)
    if r.datum_error:
        r.counters["gnss_refused"] += 1
        r.counters["gnss_far_from_datum"] += 1
        return None
    return out.fix


def correct_with_fix(r: Run, p: Fusion3dParams, fix: GnssPosition, lever: np.ndarray, stamp: float) -> bool:
    """One gated point update of the antenna (`lever`: its arm in the IMU body, m) at the fix; True when fused."""
    # The fix is of its stamp, the state of the last IMU sample (at most one IMU period apart): the antenna moved
    # by v dt in between (its rotation-induced part is second order over a few ms).
    measured = fix.position - r.filter.x.v * (stamp - r.stamp)
    m = point_measurement(r.filter.x, lever, measured, fix.covariance)
    if not fuse(r, p, "gnss", m, stamp, fix.position):
        return False
    r.counters["gnss_fused"] += 1
    r.record.corrected("gnss", r.stamp)
    return True


def correct_with_cloud(
    r: Run, p: Fusion3dParams, ndt: NdtCorrector, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]
) -> bool:
    """The cloud deskewed to the filter's time with its twist, registered from the predicted pose and, unless the
    registration is refused, one gated pose update of base_link; True when fused. r.cloud: the registered points."""
    c = r.counters
    lead = float(cloud.stamp) - r.stamp  # the points are deskewed to the filter's time
    if p.ndt_deskew:  # the deskew's twist, with one gyro sample's noise (density^2 x rate, as state() reports it)
        gyro_var = p.gyro_noise_density**2 * max(imu_rate_hz(r.imu_stamps), 1.0)
        twist, twist_cov = base_twist(r.filter, r.imu_sample[1], r.mount, gyro_var)
    else:  # the twist alone: without deskewing no covariance is added to the registration's
        twist, twist_cov = base_twist_only(r.filter, r.imu_sample[1], r.mount), None
    points = prepare_scan(cloud, mount, ScanSettings.of(p), r.rng, (twist[:3], twist[3:]), lead)
    if len(points) < MIN_SCAN_POINTS:
        c["ndt_empty"] += 1
        r.level, r.message = (
            "WARN",
            f"cloud at {cloud.stamp:.3f} s: {len(points)} points left (ndt_min_range, ndt_max_range)",
        )
        return False
    position, orientation = base_position_orientation(r.filter, r.mount)
    predicted = np.eye(4)
    predicted[:3, :3], predicted[:3, 3] = quaternion_to_matrix(orientation), position
    deskew = deskew_covariance(twist_cov, sweep_time(cloud, lead)) if p.ndt_deskew else None
    found = ndt.register(points, predicted, deskew)
    transform = found.registration.transform
    if np.all(np.isfinite(transform)):  # drawn where it registered (a non-finite one is refused below)
        # the points in the map and their values are worked out when the cloud is drawn (state_view.run_drawables)
        r.cloud = {"transform": transform, "base_points": points}
    c["ndt_registrations"] += 1
    c["ndt_score_per_point"] = found.score_per_point
    if found.refusal:
        c["ndt_not_converged" if not found.registration.converged else "ndt_low_score"] += 1
        r.refusals.add("ndt", float(cloud.stamp), refused=True)
        r.record.gated("ndt", float(cloud.stamp), None, accepted=False, forced=False)
        r.level, r.message = "WARN", f"registration at {cloud.stamp:.3f} s not fused: {found.refusal}"
        return False
    t_ib, q_ib = base_in_imu(r.mount)
    m = pose_measurement(r.filter.x, found.position, found.orientation, found.covariance, t_ib, q_ib)
    if not fuse(r, p, "ndt", m, float(cloud.stamp)):
        return False
    r.record.corrected("ndt", r.stamp)
    c["ndt_fused"] += 1
    return True


def fuse(
    r: Run, p: Fusion3dParams, source: str, m: Measurement, stamp: float, position: np.ndarray | None = None
) -> bool:
    """One gated update of `source` ("gnss" or "ndt") with the lock-out guard (gated_update.py), counted and
    recorded (`position`: a fix's, for the track); True when fused."""
    update = gated_update(
        r.filter, m, r.guard, source, p.gate_lockout_rejections, p.gate_probability, prior_variance(p)
    )
    r.record.gated(source, stamp, update.checked, update.accepted, update.forced, position)
    nis = update.checked.mahalanobis_squared / update.checked.dof
    r.refusals.add(source, stamp, refused=not (update.accepted or update.forced), nis_per_dof=nis)
    if update.forced:
        r.counters[f"{source}_lockout_resets"] += 1
    elif not update.accepted:
        r.counters[f"{source}_rejected"] += 1
    else:
        r.level, r.message = "OK", f"tracking (yaw from {r.yaw_source})"
        return True
    r.level, r.message = "WARN", refusal_message(source, stamp, update, m, p.gate_lockout_rejections)
    return update.forced

"""Fusion3dLocalizer: the ESKF over IMU, GNSS and NDT registration as a `prism_loc.backend.Estimator`.

One IMU sample: mount (TF base_link <- imu frame, else the imu_mount_* parameters: frames.py) -> before the first
state, the initializer (still window, yaw source) and then the filter seeded from its result (seeding.py) -> after
it, one ESKF propagation over [previous stamp, stamp] with the mean of the two samples (trapezoid in the
measurements, mid-point in the rotation: eskf.py). The intervals wait in `_Run.pending` until something reads the
filter (a correction, `state()`, a seed, new parameters) and are then propagated in one batch
(`Eskf.propagate_batch`, the numba kernel): the same numbers as one `propagate` per sample, at 1 / 50 of its cost.
One NavSatFix: ENU around the datum (gnss.py) -> antenna lever arm in the IMU body -> chi-square-gated point update
(measurements.point_measurement). The filter's body is the IMU; base_link's pose is composed from it for the output.
One PointCloud (with a map): deskewed with the IMU-propagated twist, registered from the predicted pose
(ndt_correction.py) -> a gated 6-DoF pose update of base_link (measurements.pose_measurement). Before the first state,
without an initial pose, a cloud at the first fix's position gives the yaw by an NDT yaw sweep.
Both corrections pass the chi-square gate with a lock-out guard (gated_update.py). The status and the values of
`prism_loc_fusion: fusion` are in `state()` (status.py); every correction's gate numbers and, every SAMPLE_PERIOD_S
of filter time, the biases and the seconds since each correction are kept in bounded `Record`s that the snapshot
copies (corrections.py; `state().series`, for plots over time).
"""

from __future__ import annotations

import copy
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import PLANAR_ROWS, EstimatorState, UpdateResult
from prism_loc.cloud.raw_view import RAW_TF_TOLERANCE_S, raw_cloud
from prism_loc.errors import UserError
from prism_loc.fusion3d.corrections import CorrectionRecord
from prism_loc.fusion3d.eskf import Eskf
from prism_loc.fusion3d.frames import antenna_in_base, base_in_imu, base_pose, imu_mount, lever_arm_in_imu, map_to_odom
from prism_loc.fusion3d.gate import LockoutGuard
from prism_loc.fusion3d.gated_update import gated_update, refusal_message
from prism_loc.fusion3d.gnss import Datum, convert_fix, datum_distance_refusal, datum_unset
from prism_loc.fusion3d.initialization import Initializer, StillSettings
from prism_loc.fusion3d.measurements import Measurement, point_measurement, pose_measurement
from prism_loc.fusion3d.ndt_correction import MIN_SCAN_POINTS, NdtCorrector, ScanSettings, corrector_for, prepare_scan
from prism_loc.fusion3d.output import base_twist
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.refusals import RefusalWindow
from prism_loc.fusion3d.relocalize import FusionRelocalization
from prism_loc.fusion3d.seeding import imu_noise, initial_filter, prior_variance, reseed
from prism_loc.fusion3d.status import COUNTERS, filter_diagnostics, fusion_values, tracking_status
from prism_loc.geometry import quaternion_from_rpy, quaternion_to_matrix, rpy_from_quaternion
from prism_loc.maps.pcd import PcdCloud
from prism_loc.messages import Imu, LaserScan, NavSatFix, Odometry, PointCloud, Transform
from prism_loc.ndt.voxel_map import ellipsoids_near
from prism_loc.tf_buffer import TfBuffer, TransformError

IMU_RATE_WINDOW = 200  # IMU samples over which imu_rate_hz is measured
YAW_SWEEP_ATTEMPTS = 3  # clouds tried for the NDT yaw sweep before leaving yaw to the GNSS track
# robot_localization's navsat_transform takes the first fix as the datum when none is given (its `datum` parameter
# unset, wait_for_datum false): the world is then ENU at the start, which is right without a map and wrong with one.
FIRST_FIX_DATUM = "first fix (datum_latitude / datum_longitude not set; as robot_localization's navsat_transform)"


@dataclass
class _Run:
    """Everything that changes while the filter runs: what snapshot() copies."""

    filter: Eskf | None = None
    initializer: Initializer | None = None
    imu_stamp: float | None = None
    imu_sample: tuple[np.ndarray, np.ndarray] | None = None  # (accel, gyro) of the previous sample
    pending: list = field(default_factory=list)  # (accel, gyro, dt) intervals not yet propagated (_propagated)
    datum: Datum | None = None
    mount: tuple[np.ndarray, np.ndarray] | None = None  # (t, q) base_link <- imu, fixed at the start
    stamp: float | None = None
    yaw_source: str = ""
    level: str = "OK"
    message: str = ""
    counters: dict[str, float] = field(default_factory=dict)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    guard: LockoutGuard = field(default_factory=LockoutGuard)
    imu_stamps: deque = field(default_factory=lambda: deque(maxlen=IMU_RATE_WINDOW))
    record: CorrectionRecord = field(default_factory=CorrectionRecord)  # the series, the seconds since corrections
    cloud: dict[str, np.ndarray] | None = None  # drawables["cloud"] of the last registration
    sweeps: int = 0  # NDT yaw sweeps tried
    refusals: RefusalWindow = field(default_factory=RefusalWindow)  # the recent share of refused corrections
    datum_source: str = "parameters"  # or FIRST_FIX_DATUM
    started_moving: bool = False  # the first state came from a steady drive, not rest (no gyro bias from it)
    datum_error: str = ""  # why the last good fix was refused for its distance from the datum ("" when it was not)


class Fusion3dLocalizer:
    name: ClassVar[str] = "fusion3d"
    Params: ClassVar[type] = Fusion3dParams
    map_kind: ClassVar[str] = "point_cloud"
    inputs: ClassVar[tuple[str, ...]] = ("imu", "gnss", "points")
    capabilities: ClassVar[frozenset] = frozenset({"global_localization"})  # with a map (relocalize.py)
    map_required: ClassVar[bool] = False  # without a map: IMU + GNSS only (no NDT corrections)
    needs_odometry: ClassVar[bool] = False  # without wheel odometry it publishes map -> base_link

    def __init__(self, params: Fusion3dParams, cloud_map: Any = None, seed: int = 0) -> None:
        if not isinstance(params, Fusion3dParams):
            raise UserError(f"fusion3d: expected Fusion3dParams, got {type(params).__name__}")
        self.params = params
        self.cloud_map = cloud_map
        self._map_points = None
        if cloud_map is not None:
            xyz = cloud_map.xyz if isinstance(cloud_map, PcdCloud) else cloud_map
            self._map_points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
            if len(self._map_points) == 0:
                raise UserError("fusion3d: the point-cloud map is empty")
        self.ndt: NdtCorrector | None = corrector_for(None, self._map_points, params)
        self.tf = TfBuffer()
        self._r = _Run(counters=dict.fromkeys(COUNTERS, 0.0), rng=np.random.default_rng(seed))
        self._r.refusals.window = params.refusal_window
        unset = datum_unset(params.datum_latitude, params.datum_longitude)
        if params.datum_from_first_fix or (unset and self.ndt is None):  # without a map any ENU origin will do
            self._r.datum_source = (
                "first fix (datum_from_first_fix)" if params.datum_from_first_fix else FIRST_FIX_DATUM
            )
        else:  # with a map an unset datum refuses every fix (add_gnss): the map's origin is not the first fix
            self._r.datum = Datum(params.datum_latitude, params.datum_longitude, params.datum_altitude)
        self._pending_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._raw_cloud: dict[str, Any] | None = None  # drawn before the start; not filter state, not snapshotted
        self._reloc = FusionRelocalization(params, self._map_points, None if self.ndt is None else self.ndt.ndt_map)

    # -- the Estimator protocol ----------------------------------------------------------------------------

    def set_params(self, params: Fusion3dParams) -> None:
        """Noise and gate changes apply at the next sample; mount, datum and still settings at the next start."""
        if not isinstance(params, Fusion3dParams):
            raise UserError(f"fusion3d: expected Fusion3dParams, got {type(params).__name__}")
        self.ndt = corrector_for(self.ndt, self._map_points, params)
        self.params = params
        self._reloc.set_params(params, None if self.ndt is None else self.ndt.ndt_map)
        self._r.refusals.window = params.refusal_window
        if self._r.filter is not None:
            self._propagated().noise = imu_noise(params)  # the intervals before the change with the old noise

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """A planar x y yaw. Before the start: the yaw source (roll and pitch from gravity, position from the fix
        when there is one). A running filter keeps its attitude, height, biases: its yaw and x y are moved there,
        their uncertainty reset to the initial_* standard deviations."""
        r, p = self._r, self.params
        if not p.use_initial_pose:
            r.counters["initial_poses_ignored"] += 1
            return
        self._reloc.cancel()  # the user's pose wins over a running search
        pose = np.asarray(pose, dtype=float)
        position = np.array([pose[0], pose[1], 0.0])
        orientation = quaternion_from_rpy(0.0, 0.0, float(pose[2]))
        if r.filter is None:
            self._pending_pose = (position, orientation)
            if r.initializer is not None:  # keep its still window: a new one would wait for another
                r.initializer.set_initial_pose(position, orientation)
                self._try_start(r.initializer)
            return
        self._reseed(float(pose[0]), float(pose[1]), float(pose[2]))

    def start_global_localization(self, stamp: float | None = None) -> None:
        """Search the whole map from the next cloud on (relocalize.py); the filter keeps running meanwhile."""
        if not self._reloc.available:
            self._r.level, self._r.message = "WARN", "global localization needs a .pcd map (--map)"
            return
        self._reloc.start(float("nan") if stamp is None else float(stamp))

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.tf.add(transform, static)

    def add_odometry(self, odometry: Odometry) -> None:
        return None  # wheel odometry is not fused (yet)

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        return None  # a 3D backend

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        r, p, c = self._r, self.params, self._r.counters
        c["clouds"] += 1
        if r.filter is None:
            self._raw_cloud = raw_cloud(cloud, self.tf, (p.odom_frame_id, p.base_frame_id), RAW_TF_TOLERANCE_S)
        if self.ndt is None:
            c["clouds_without_map"] += 1
            return None
        try:
            mount = self.tf.lookup(p.base_frame_id, cloud.frame_id, None)
        except TransformError as exc:
            c["cloud_tf_failures"] += 1
            r.level, r.message = (
                "WARN",
                f"cloud at {cloud.stamp:.3f} s skipped: no TF {p.base_frame_id} <- {cloud.frame_id}: {exc}",
            )
            return None
        starting = r.filter is None and self._pending_pose is None and not self._reloc.ever_started
        lost = r.filter is not None and self._reloc.lost(r.record.seconds_since(r.stamp), float(cloud.stamp))
        if (starting and p.global_localization_at_start) or lost:
            self.start_global_localization(float(cloud.stamp))
        if self._reloc.active:
            self._relocalize(cloud, mount)
        if r.filter is None:
            self._register_before_start(cloud, mount)
            self._yaw_sweep(cloud, mount)
            return None
        if self._reloc.active:
            return None  # lost: the registrations from the filter's pose were refused for seconds
        self._propagated()
        start = time.perf_counter()
        lead = float(cloud.stamp) - r.stamp  # the points are deskewed to the filter's time
        twist = base_twist(r.filter, r.imu_sample[1], r.mount, 0.0)[0]
        points = prepare_scan(cloud, mount, ScanSettings.of(self.params), r.rng, (twist[:3], twist[3:]), lead)
        if len(points) < MIN_SCAN_POINTS:
            c["ndt_empty"] += 1
            r.level, r.message = (
                "WARN",
                f"cloud at {cloud.stamp:.3f} s: {len(points)} points left (ndt_min_range, ndt_max_range)",
            )
            return None
        position, orientation, _ = base_pose(r.filter, r.mount)
        predicted = np.eye(4)
        predicted[:3, :3], predicted[:3, 3] = quaternion_to_matrix(orientation), position
        found = self.ndt.register(points, predicted)
        transform = found.registration.transform
        if np.all(np.isfinite(transform)):  # drawn where it registered (a non-finite one is refused below)
            map_points = points @ transform[:3, :3].T + transform[:3, 3]
            r.cloud = {"points": map_points.astype(np.float32), "values": self.ndt.point_values(transform, points)}
        c["ndt_registrations"] += 1
        c["ndt_score_per_point"] = found.score_per_point
        if found.refusal:
            c["ndt_not_converged" if not found.registration.converged else "ndt_low_score"] += 1
            r.refusals.add("ndt", float(cloud.stamp), refused=True)
            r.record.gated("ndt", float(cloud.stamp), None, accepted=False, forced=False)
            r.level, r.message = "WARN", f"registration at {cloud.stamp:.3f} s not fused: {found.refusal}"
            return None
        t_ib, q_ib = base_in_imu(r.mount)
        m = pose_measurement(r.filter.x, found.position, found.orientation, found.covariance, t_ib, q_ib)
        if not self._fuse("ndt", m, float(cloud.stamp)):
            return None
        r.record.corrected("ndt", r.stamp)
        c["ndt_fused"] += 1
        c["update_ms"] = (time.perf_counter() - start) * 1e3
        return self._result(r.stamp, c["update_ms"])

    def add_imu(self, msg: Imu) -> None:
        r, p = self._r, self.params
        stamp = float(msg.stamp)
        accel = np.asarray(msg.linear_acceleration, dtype=float)
        gyro = np.asarray(msg.angular_velocity, dtype=float)
        r.counters["imu_samples"] += 1
        if r.filter is None:
            init = self._initializer(msg.frame_id)
            init.add_imu(stamp, accel, gyro)
            self._try_start(init)
            r.imu_stamp, r.imu_sample = stamp, (accel, gyro)
            return
        if r.imu_stamp is not None and stamp <= r.imu_stamp:
            r.counters["imu_out_of_order"] += 1
            return
        r.imu_stamps.append(stamp)
        dt = stamp - r.imu_stamp
        if dt > p.imu_max_dt:
            r.counters["imu_gaps"] += 1
            r.level, r.message = "WARN", f"IMU gap of {dt:.3f} s at {stamp:.3f} s (> imu_max_dt): not integrated"
        else:
            prev_accel, prev_gyro = r.imu_sample
            r.pending.append((0.5 * (prev_accel + accel), 0.5 * (prev_gyro + gyro), dt))
        r.imu_stamp, r.imu_sample, r.stamp = stamp, (accel, gyro), stamp
        r.record.sample_if_due(stamp, r.filter.x)  # the biases only, which propagation does not change

    def add_gnss(self, msg: NavSatFix) -> UpdateResult | None:
        r, p = self._r, self.params
        r.counters["gnss_fixes"] += 1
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
        if r.datum_error:  # an ERROR until a fix within the distance comes (state())
            r.counters["gnss_refused"] += 1
            r.counters["gnss_far_from_datum"] += 1
            return None
        if r.filter is None:
            if r.initializer is None:  # no IMU sample yet: the mount is not known, the next fix will do
                r.counters["gnss_before_imu"] += 1
                return None
            r.initializer.add_fix(out.fix, antenna_in_base(self.tf, p, p.gnss_frame_id or msg.frame_id))
            self._try_start(r.initializer)
            return None
        self._propagated()
        start = time.perf_counter()
        lever = lever_arm_in_imu(antenna_in_base(self.tf, p, p.gnss_frame_id or msg.frame_id), r.mount)
        # The fix is of its stamp, the state of the last IMU sample (at most one IMU period apart): the antenna moved
        # by v dt in between (its rotation-induced part is second order over a few ms).
        measured = out.fix.position - r.filter.x.v * (float(msg.stamp) - r.stamp)
        m = point_measurement(r.filter.x, lever, measured, out.fix.covariance)
        accepted = self._fuse("gnss", m, float(msg.stamp), out.fix.position)
        if not accepted:
            return None
        r.counters["gnss_fused"] += 1
        r.record.corrected("gnss", r.stamp)
        return self._result(r.stamp, (time.perf_counter() - start) * 1e3)

    def snapshot(self) -> Any:
        self._propagated()
        return copy.deepcopy((self._r, self._pending_pose, self.params, self._reloc.snapshot()))

    def restore(self, snapshot: Any) -> None:
        self._r, self._pending_pose, self.params, reloc = copy.deepcopy(snapshot)
        self._reloc.restore(reloc)
        self._raw_cloud = None  # the replay from the snapshot brings the next one

    def state(self) -> EstimatorState:
        self._propagated()
        r, p = self._r, self.params
        diagnostics: dict[str, Any] = dict(r.counters)
        drawables = self._drawables()
        diagnostics["datum_source"] = r.datum_source
        if r.filter is None:
            waiting = r.initializer.waiting_for() if r.initializer is not None else "waiting for IMU samples"
            diagnostics.update(self.fusion_values())
            state = EstimatorState(
                stamp=r.stamp,
                initialized=False,
                level="ERROR" if r.datum_error else "OK",
                message=r.datum_error or waiting,
                diagnostics=diagnostics,
                drawables=drawables,
                series=r.record.series(),
            )
            self._reloc.fill_state(state)
            return state
        position, orientation, cov6 = base_pose(r.filter, r.mount)
        yaw = float(rpy_from_quaternion(orientation)[2])
        to_odom = self._map_to_odom(position, yaw)
        values = self._fusion_values(float(np.trace(cov6[:3, :3])), to_odom is not None)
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
        state = EstimatorState(
            stamp=r.stamp,
            initialized=True,
            pose=np.array([position[0], position[1], yaw]),
            covariance=cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(),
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
            series=r.record.series(),
        )
        self._reloc.fill_state(state)
        return state

    def fusion_values(self) -> dict[str, Any]:
        """The values of the `prism_loc_fusion: fusion` status (status.fusion_values). Seconds since a correction
        count from the filter's start when none came yet; the frames say what the published TF is."""
        r = self._r
        if r.filter is None:
            return self._fusion_values(0.0, False)
        position, orientation, cov6 = base_pose(self._propagated(), r.mount)
        odom = self._map_to_odom(position, float(rpy_from_quaternion(orientation)[2])) is not None
        return self._fusion_values(float(np.trace(cov6[:3, :3])), odom)

    def measurement_field(self) -> np.ndarray | None:
        return None

    # -- pieces ---------------------------------------------------------------------------------------------

    def _propagated(self) -> Eskf:
        """The running filter with every pending IMU interval propagated (one `propagate_batch`)."""
        r = self._r
        if r.pending:
            accels, gyros, dts = zip(*r.pending, strict=True)
            r.pending.clear()
            r.filter.propagate_batch(np.array(accels), np.array(gyros), np.array(dts))
        return r.filter

    def _fusion_values(self, position_trace: float, odom: bool) -> dict[str, Any]:
        """fusion_values with base_link's position variance trace (m^2) and whether map -> odom is known, which
        state() has at hand (computed again they were a third of its time, called after every update)."""
        r = self._r
        since = r.record.seconds_since(r.stamp)
        return fusion_values(r.counters, r.imu_stamps, since, position_trace, odom, r.yaw_source, self.params)

    def _result(self, stamp: float, update_ms: float) -> UpdateResult:
        position, orientation, cov6 = base_pose(self._r.filter, self._r.mount)
        yaw = float(rpy_from_quaternion(orientation)[2])
        return UpdateResult(
            stamp,
            np.array([position[0], position[1], yaw]),
            cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(),
            particle_count=0,
            ess=0.0,
            update_ms=update_ms,
            position=position,
            orientation=orientation,
            pose_covariance=cov6,
        )

    def _fuse(self, source: str, m: Measurement, stamp: float, position: np.ndarray | None = None) -> bool:
        """One gated update of `source` ("gnss" or "ndt") with the lock-out guard (gated_update.py), counted and
        recorded (`position`: a fix's, for the track); True when fused."""
        r, p = self._r, self.params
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

    def _drawables(self) -> dict[str, Any]:
        r = self._r
        out: dict[str, Any] = {}
        if r.cloud is not None:
            out["cloud"] = r.cloud
        if self.ndt is not None and r.filter is not None:  # the voxels the scans register against, as ndt3d draws
            out["ellipsoids"] = ellipsoids_near(self.ndt.ndt_map, r.filter.x.p)
        out.update(r.record.gnss_drawables())  # the recent fixes as markers, the track through all of them
        if r.filter is None and self._raw_cloud is not None:
            out["raw_cloud"] = dict(self._raw_cloud)  # new arrays per cloud, never changed
        return out

    def _register_before_start(self, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]) -> None:
        """Before the start, from a given pose: the cloud registered from the last registration (not deskewed: the
        motion is not known yet, and every sweep's skew is alike), for the initializer's stillness and velocity
        without GNSS (initialization.Initializer.add_registration)."""
        init = self._r.initializer
        start = None if init is None else init.registration_start()
        if start is None:
            return
        points = prepare_scan(cloud, mount, ScanSettings.of(self.params), self._r.rng, None)
        if len(points) < MIN_SCAN_POINTS:
            return
        found = self.ndt.register(points, start)
        self._r.counters["ndt_registrations_before_start"] += 1
        if not found.refusal:
            init.add_registration(float(cloud.stamp), found.registration.transform, found.covariance)

    def _yaw_sweep(self, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]) -> None:
        """Before the start, without an initial pose: the yaw of the best NDT registration over yaw_sweep_count yaws
        at the fix's position (roll and pitch from gravity); tried on YAW_SWEEP_ATTEMPTS clouds at most."""
        r, p = self._r, self.params
        init = r.initializer
        if init is None or p.yaw_sweep_count == 0 or r.sweeps >= YAW_SWEEP_ATTEMPTS:
            return
        origin = init.sweep_origin()
        if origin is None:
            return
        r.sweeps += 1
        points = prepare_scan(cloud, mount, ScanSettings.of(self.params), r.rng, None)
        found = self.ndt.yaw_sweep(points, *origin, p.yaw_sweep_count) if len(points) >= MIN_SCAN_POINTS else None
        if found is None:
            r.counters["yaw_sweeps_failed"] += 1
            return
        init.set_yaw(found[0], "ndt_yaw_sweep")
        self._try_start(init)

    def _relocalize(self, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]) -> None:
        """Feed the search; a commit is the initial pose before the start and re-seeds a running filter."""
        r = self._r
        committed = self._reloc.add_cloud(cloud, mount, r.rng)
        if committed is None:
            if r.filter is not None:
                r.level, r.message = "WARN", f"lost: relocalization {self._reloc.status}"
            return
        x, y, yaw = float(committed[0, 3]), float(committed[1, 3]), float(np.arctan2(committed[1, 0], committed[0, 0]))
        if r.filter is None:
            self._pending_pose = (committed[:3, 3].copy(), quaternion_from_rpy(0.0, 0.0, yaw))
            if r.initializer is not None:  # else the first IMU sample's initializer takes it
                r.initializer.set_initial_pose(*self._pending_pose)
                self._try_start(r.initializer)
            return
        self._reseed(x, y, yaw)
        r.yaw_source = "global localization"
        r.message = f"relocalized at x {x:.2f} y {y:.2f} yaw {yaw:.3f}"

    def _reseed(self, x: float, y: float, yaw: float) -> None:
        """Move a running filter's base_link to (x, y, yaw) (seeding.reseed)."""
        r = self._r
        reseed(self._propagated(), r.mount, x, y, yaw, self.params)
        r.yaw_source = "initial_pose"
        r.counters["reseeds"] += 1
        r.level, r.message = "OK", f"re-seeded at x {x:.2f} y {y:.2f} yaw {yaw:.3f} (initial pose)"

    def _initializer(self, imu_frame: str | None) -> Initializer:
        r, p = self._r, self.params
        if r.initializer is None:
            r.mount = imu_mount(self.tf, p, imu_frame)
            lever_base = np.array([p.gnss_antenna_x, p.gnss_antenna_y, p.gnss_antenna_z])
            still = StillSettings(p.still_window, p.still_accel_std_max, p.still_gyro_std_max)
            r.initializer = Initializer(r.mount[1], still, lever_base, p.yaw_track_min_distance, p.yaw_track_max_turn)
            if self._pending_pose is not None:
                r.initializer.set_initial_pose(*self._pending_pose)
        return r.initializer

    def _try_start(self, init: Initializer) -> None:
        """Start the filter (seeding.initial_filter) once the initializer has its state; until then say why not."""
        start = init.result()
        if start is None:
            self._r.message = init.waiting_for()
            return
        r = self._r
        r.filter = initial_filter(start, r.mount, self.params)
        r.stamp, r.yaw_source, r.record.started_at = start.stamp, start.yaw_source, start.stamp
        r.started_moving = start.moving
        if start.position_source == "gnss":
            self._reloc.cancel()  # the fix gives the position, the NDT yaw sweep or the track the yaw
        bias = "gyro bias 0 (moving at the start)" if start.moving else "gyro bias from the still window"
        r.level, r.message = (
            "OK",
            f"started: yaw from {start.yaw_source}, position from {start.position_source}, {bias}",
        )

    def _map_to_odom(self, position: np.ndarray, yaw: float) -> np.ndarray | None:
        """map -> odom (frames.map_to_odom) at the filter's time; None without the odom -> base_link TF."""
        p = self.params
        return map_to_odom(self.tf, p.odom_frame_id, p.base_frame_id, self._r.stamp, position, yaw)

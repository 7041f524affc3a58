"""Fusion3dLocalizer: the ESKF over IMU, GNSS and NDT registration as a `prism_loc.backend.Estimator`.

One IMU sample: mount (TF base_link <- imu frame, else the imu_mount_* parameters) -> before the first state, the
initializer (still window, yaw source) -> after it, one ESKF propagation over [previous stamp, stamp] with the mean of
the two samples (trapezoid in the measurements, mid-point in the rotation: eskf.py).
One NavSatFix: ENU around the datum (gnss.py) -> antenna lever arm in the IMU body -> chi-square-gated point update
(measurements.point_measurement). The filter's body is the IMU; base_link's pose is composed from it for the output.
One PointCloud (with a map): deskewed with the IMU-propagated twist, registered from the predicted pose
(ndt_correction.py) -> a gated 6-DoF pose update of base_link (measurements.pose_measurement). Before the first state,
without an initial pose, a cloud at the first fix's position gives the yaw by an NDT yaw sweep.
Both corrections pass the chi-square gate with a lock-out guard (gate.LockoutGuard). The status and the values of
`prism_loc_fusion: fusion` are in `state()` (`fusion_values`); every correction's gate numbers and, every
SAMPLE_PERIOD_S of filter time, the biases and the seconds since each correction are kept in bounded `Record`s that
the snapshot copies (`state().series`, for plots over time).
"""

from __future__ import annotations

import copy
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import PLANAR_ROWS, EstimatorState, UpdateResult
from prism_loc.errors import UserError
from prism_loc.evaluation.history import Record
from prism_loc.fusion3d.eskf import DAB, DP, DTH, DV, DWB, ERROR_DIM, Eskf, ImuNoise, NominalState
from prism_loc.fusion3d.gate import GateResult, LockoutGuard, gate
from prism_loc.fusion3d.gnss import Datum, convert_fix
from prism_loc.fusion3d.initialization import Initializer, InitialState, StillSettings
from prism_loc.fusion3d.measurements import Measurement, body_pose_of, point_measurement, pose_measurement
from prism_loc.fusion3d.ndt_correction import MIN_SCAN_POINTS, NdtCorrector, ScanSettings, prepare_scan
from prism_loc.fusion3d.output import base_twist
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import quaternion_from_rpy, rotation_matrix, rpy_from_quaternion, skew
from prism_loc.geometry import (
    compose,
    inverse,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_rotate,
    quaternion_to_matrix,
)
from prism_loc.maps.pcd import PcdCloud
from prism_loc.messages import Imu, LaserScan, NavSatFix, Odometry, PointCloud, Transform
from prism_loc.ndt.voxel_map import ellipsoids_near
from prism_loc.tf_buffer import TfBuffer, TransformError

IMU_RATE_WINDOW = 200  # IMU samples over which imu_rate_hz is measured
GNSS_MARKERS = 300  # recent fixes drawn as markers (the track is drawn through every recorded one)
# One row per gated correction: the squared Mahalanobis distance of its innovation, the gate's chi-square threshold
# at gate_probability and its degrees of freedom (NaN when refused before the gate: an NDT registration that did not
# converge or scored low), whether it was fused (1) and whether ungated by the lock-out guard (1).
CORRECTION_COLUMNS = ("stamp", "mahalanobis_squared", "threshold", "dof", "accepted", "forced")
GNSS_COLUMNS = (*CORRECTION_COLUMNS, "x", "y", "z")  # m, the fix (antenna) in the map frame (ENU)
SAMPLE_COLUMNS = ("stamp", "accel_bias_x", "accel_bias_y", "accel_bias_z", "gyro_bias_x", "gyro_bias_y",
                  "gyro_bias_z", "seconds_since_gnss_correction", "seconds_since_ndt_correction")  # fmt: skip
SAMPLE_PERIOD_S = 0.1  # s of filter time between rows of the "filter" series
RECORD_ROWS = 36_000  # rows kept per series: an hour of 10 Hz NDT corrections or of samples
YAW_SWEEP_ATTEMPTS = 3  # clouds tried for the NDT yaw sweep before leaving yaw to the GNSS track


@dataclass
class _Run:
    """Everything that changes while the filter runs: what snapshot() copies."""

    filter: Eskf | None = None
    initializer: Initializer | None = None
    imu_stamp: float | None = None
    imu_sample: tuple[np.ndarray, np.ndarray] | None = None  # (accel, gyro) of the previous sample
    datum: Datum | None = None
    mount: tuple[np.ndarray, np.ndarray] | None = None  # (t, q) base_link <- imu, fixed at the start
    stamp: float | None = None
    yaw_source: str = ""
    level: str = "OK"
    message: str = ""
    counters: dict[str, float] = field(default_factory=dict)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    guard: LockoutGuard = field(default_factory=LockoutGuard)
    started_at: float | None = None  # s, the filter's first stamp
    last_ndt: float | None = None  # s, filter time of the last fused registration
    last_gnss: float | None = None  # s, filter time of the last fused fix
    imu_stamps: deque = field(default_factory=lambda: deque(maxlen=IMU_RATE_WINDOW))
    gnss: Record = field(default_factory=lambda: Record(GNSS_COLUMNS, RECORD_ROWS))  # every gated fix
    ndt: Record = field(default_factory=lambda: Record(CORRECTION_COLUMNS, RECORD_ROWS))  # every registration
    samples: Record = field(default_factory=lambda: Record(SAMPLE_COLUMNS, RECORD_ROWS))  # biases, seconds since
    next_sample: float = -math.inf  # s, filter time of the next row of `samples`
    closed_gap: dict[str, float] = field(default_factory=dict)  # s, source -> the gap its last correction closed
    cloud: dict[str, np.ndarray] | None = None  # drawables["cloud"] of the last registration
    sweeps: int = 0  # NDT yaw sweeps tried


class Fusion3dLocalizer:
    name: ClassVar[str] = "fusion3d"
    Params: ClassVar[type] = Fusion3dParams
    map_kind: ClassVar[str] = "point_cloud"
    inputs: ClassVar[tuple[str, ...]] = ("imu", "gnss", "points")
    capabilities: ClassVar[frozenset] = frozenset()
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
        self.ndt: NdtCorrector | None = None
        self._build_ndt(params)
        self.tf = TfBuffer()
        self._r = _Run(counters=dict.fromkeys(_COUNTERS, 0.0), rng=np.random.default_rng(seed))
        self._r.datum = None if params.datum_from_first_fix else self._param_datum(params)
        self._pending_pose: tuple[np.ndarray, np.ndarray] | None = None

    # -- the Estimator protocol ----------------------------------------------------------------------------

    def set_params(self, params: Fusion3dParams) -> None:
        """Noise and gate changes apply at the next sample; mount, datum and still settings at the next start."""
        if not isinstance(params, Fusion3dParams):
            raise UserError(f"fusion3d: expected Fusion3dParams, got {type(params).__name__}")
        self._build_ndt(params)
        self.params = params
        if self._r.filter is not None:
            self._r.filter.noise = _noise(params)

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """A planar x y yaw. Before the start: the yaw source (roll and pitch from gravity, position from the fix
        when there is one). A running filter keeps its attitude, height, biases: its yaw and x y are moved there,
        their uncertainty reset to the initial_* standard deviations."""
        r, p = self._r, self.params
        if not p.use_initial_pose:
            r.counters["initial_poses_ignored"] += 1
            return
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

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.tf.add(transform, static)

    def add_odometry(self, odometry: Odometry) -> None:
        return None  # wheel odometry is not fused (yet)

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        return None  # a 3D backend

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        r, p, c = self._r, self.params, self._r.counters
        c["clouds"] += 1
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
        if r.filter is None:
            self._yaw_sweep(cloud, mount)
            return None
        start = time.perf_counter()
        lead = float(cloud.stamp) - r.stamp  # the points are deskewed to the filter's time
        twist = base_twist(r.filter, r.imu_sample[1], r.mount, 0.0)[0]
        points = prepare_scan(cloud, mount, self._scan_settings(), r.rng, (twist[:3], twist[3:]), lead)
        if len(points) < MIN_SCAN_POINTS:
            c["ndt_empty"] += 1
            r.level, r.message = (
                "WARN",
                f"cloud at {cloud.stamp:.3f} s: {len(points)} points left (ndt_min_range, ndt_max_range)",
            )
            return None
        position, orientation, _ = self._base_pose()
        predicted = np.eye(4)
        predicted[:3, :3], predicted[:3, 3] = quaternion_to_matrix(orientation), position
        found = self.ndt.register(points, predicted)
        transform = found.registration.transform
        map_points = points @ transform[:3, :3].T + transform[:3, 3]
        r.cloud = {"points": map_points.astype(np.float32), "values": self.ndt.point_values(transform, points)}
        c["ndt_registrations"] += 1
        c["ndt_score_per_point"] = found.score_per_point
        if found.refusal:
            c["ndt_not_converged" if not found.registration.converged else "ndt_low_score"] += 1
            self._record("ndt", float(cloud.stamp), None, accepted=False, forced=False)
            r.level, r.message = "WARN", f"registration at {cloud.stamp:.3f} s not fused: {found.refusal}"
            return None
        t_ib, q_ib = self._base_in_imu()
        m = pose_measurement(r.filter.x, found.position, found.orientation, found.covariance, t_ib, q_ib)
        if not self._fuse("ndt", m, float(cloud.stamp)):
            return None
        self._corrected("ndt")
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
            r.filter.propagate(0.5 * (prev_accel + accel), 0.5 * (prev_gyro + gyro), dt)
        r.imu_stamp, r.imu_sample, r.stamp = stamp, (accel, gyro), stamp
        if stamp >= r.next_sample:
            self._sample()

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
        if r.filter is None:
            if r.initializer is None:  # no IMU sample yet: the mount is not known, the next fix will do
                r.counters["gnss_before_imu"] += 1
                return None
            r.initializer.add_fix(out.fix, self._antenna_in_base(p.gnss_frame_id or msg.frame_id))
            self._try_start(r.initializer)
            return None
        start = time.perf_counter()
        lever = self._antenna_in_imu(p.gnss_frame_id or msg.frame_id)
        # The fix is of its stamp, the state of the last IMU sample (at most one IMU period apart): the antenna moved
        # by v dt in between (its rotation-induced part is second order over a few ms).
        measured = out.fix.position - r.filter.x.v * (float(msg.stamp) - r.stamp)
        m = point_measurement(r.filter.x, lever, measured, out.fix.covariance)
        accepted = self._fuse("gnss", m, float(msg.stamp), out.fix.position)
        if not accepted:
            return None
        r.counters["gnss_fused"] += 1
        self._corrected("gnss")
        return self._result(r.stamp, (time.perf_counter() - start) * 1e3)

    def snapshot(self) -> Any:
        return copy.deepcopy((self._r, self._pending_pose, self.params))

    def restore(self, snapshot: Any) -> None:
        self._r, self._pending_pose, self.params = copy.deepcopy(snapshot)

    def state(self) -> EstimatorState:
        r = self._r
        diagnostics: dict[str, Any] = dict(r.counters)
        drawables = self._drawables()
        if r.filter is None:
            waiting = r.initializer.waiting_for() if r.initializer is not None else "waiting for IMU samples"
            diagnostics.update(self.fusion_values())
            return EstimatorState(
                stamp=r.stamp,
                initialized=False,
                message=waiting,
                diagnostics=diagnostics,
                drawables=drawables,
                series=self._series(),
            )
        position, orientation, cov6 = self._base_pose()
        yaw = float(rpy_from_quaternion(orientation)[2])
        map_to_odom = self._map_to_odom(position, yaw)
        level, message = r.level, r.message or f"tracking (yaw from {r.yaw_source})"
        if map_to_odom is None and not self.params.map_to_base_fallback:
            level = "WARN"
            message = f"no {self.params.odom_frame_id} -> {self.params.base_frame_id} TF and map_to_base_fallback off"
        values = self.fusion_values()
        quiet = min(values["seconds_since_ndt_correction"], values["seconds_since_gnss_correction"])
        if quiet > self.params.correction_timeout:
            level = "ERROR" if level == "ERROR" else "WARN"
            message = (
                f"no GNSS or NDT correction for {quiet:.1f} s (> correction_timeout): dead reckoning on the IMU, "
                f"the covariance grows (position trace {values['covariance_trace_position']:.3f} m^2)"
            )
        diagnostics.update(values)
        diagnostics.update(
            gate_rejected=float(r.filter.rejected),
            cov_trace_xy=float(cov6[0, 0] + cov6[1, 1]),
            yaw_var=float(cov6[5, 5]),
            accel_bias_norm=float(np.linalg.norm(r.filter.x.accel_bias)),
            gyro_bias_norm=float(np.linalg.norm(r.filter.x.gyro_bias)),
        )
        gyro_var = self.params.gyro_noise_density**2 * max(values["imu_rate_hz"], 1.0)
        twist, twist_cov = base_twist(r.filter, r.imu_sample[1], r.mount, gyro_var)
        return EstimatorState(
            stamp=r.stamp,
            initialized=True,
            pose=np.array([position[0], position[1], yaw]),
            covariance=cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(),
            position=position,
            orientation=orientation,
            pose_covariance=cov6,
            twist=twist,
            twist_covariance=twist_cov,
            map_to_odom=map_to_odom,
            level=level,
            message=message,
            diagnostics=diagnostics,
            drawables=drawables,
            series=self._series(),
        )

    def fusion_values(self) -> dict[str, Any]:
        """The values of the `prism_loc_fusion: fusion` status (`FUSION_VALUE_KEYS`). Seconds since a correction
        count from the filter's start when none came yet; the frames say what the published TF is."""
        r, p = self._r, self.params
        stamps = r.imu_stamps
        rate = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 1 and stamps[-1] > stamps[0] else 0.0
        since = self._seconds_since()
        trace = 0.0
        odom = False
        if r.filter is not None:
            position, orientation, cov6 = self._base_pose()
            trace = float(np.trace(cov6[:3, :3]))
            odom = self._map_to_odom(position, float(rpy_from_quaternion(orientation)[2])) is not None
        fallback = not odom and p.map_to_base_fallback
        return {
            "imu_rate_hz": float(rate),
            "imu_gaps_total": float(r.counters["imu_gaps"]),
            "seconds_since_ndt_correction": since["ndt"],
            "seconds_since_gnss_correction": since["gnss"],
            "ndt_rejected_total": float(r.counters["ndt_rejected"]),
            "gnss_rejected_total": float(r.counters["gnss_rejected"]),
            "covariance_trace_position": trace,
            "tf_child_frame": p.odom_frame_id if odom else p.base_frame_id,
            "map_to_base_fallback_active": float(fallback),
            "yaw_source": r.yaw_source,
        }

    def measurement_field(self) -> np.ndarray | None:
        return None

    # -- pieces ---------------------------------------------------------------------------------------------

    def _result(self, stamp: float, update_ms: float) -> UpdateResult:
        position, orientation, cov6 = self._base_pose()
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
        """One gated update of `source` ("gnss" or "ndt"), counted and recorded (`position`: a fix's, for the track);
        after gate_lockout_rejections rejections in a row the measurement is fused ungated, the uncertainty first
        widened by its residual squared (position, and attitude for a pose), so that it is a one-sigma innovation
        (the lock-out guard, gate.LockoutGuard)."""
        r, p = self._r, self.params
        forced = r.guard.due(source, p.gate_lockout_rejections)
        if forced:
            f = r.filter
            # what the gate would have said, for the record: the update below is not gated
            checked = gate(m.residual, f.innovation_covariance(m.jacobian, m.noise), p.gate_probability)
            f.P[DP, DP] += np.diag(m.residual[:3] ** 2)
            if len(m.residual) == 6:
                f.P[DTH, DTH] += np.eye(3) * float(m.residual[3:] @ m.residual[3:])
            outcome = f.update(m.residual, m.jacobian, m.noise, gate_probability=None)
        else:
            outcome = r.filter.update(m.residual, m.jacobian, m.noise, gate_probability=p.gate_probability)
            checked = outcome.gate
        r.guard.record(source, outcome.accepted, forced)
        self._record(source, stamp, checked, outcome.accepted, forced, position)
        name = "GNSS fix" if source == "gnss" else "NDT registration"
        if forced:
            r.counters[f"{source}_lockout_resets"] += 1
            r.level = "WARN"
            r.message = (
                f"{name} at {stamp:.3f} s fused ungated after {p.gate_lockout_rejections} consecutive gate rejections "
                f"(gate_lockout_rejections): uncertainty widened to its residual {np.linalg.norm(m.residual[:3]):.2f} m"
            )
            return True
        if not outcome.accepted:
            r.counters[f"{source}_rejected"] += 1
            r.level = "WARN"
            r.message = (
                f"{name} at {stamp:.3f} s rejected by the gate: Mahalanobis^2 "
                f"{outcome.gate.mahalanobis_squared:.1f} > {outcome.gate.threshold:.1f} (gate_probability)"
            )
            return False
        r.level, r.message = "OK", f"tracking (yaw from {r.yaw_source})"
        return True

    def _record(
        self,
        source: str,
        stamp: float,
        checked: GateResult | None,
        accepted: bool,
        forced: bool,
        position: np.ndarray | None = None,
    ) -> None:
        """A row of the `source` series (CORRECTION_COLUMNS; a fix's position after them); NaN gate numbers for a
        registration refused before the gate."""
        gate_numbers = (
            (math.nan,) * 3 if checked is None else (checked.mahalanobis_squared, checked.threshold, checked.dof)
        )
        row = (stamp, *gate_numbers, float(accepted), float(forced))
        if source == "gnss":
            self._r.gnss.append(*row, *np.asarray(position, dtype=float))
        else:
            self._r.ndt.append(*row)

    def _corrected(self, source: str) -> None:
        """A fused correction of `source` ("gnss", "ndt") at the filter's time: the gap it closes is kept (for the
        samples), then the clock of seconds since it restarts."""
        r = self._r
        r.closed_gap[source] = self._seconds_since()[source]
        if source == "gnss":
            r.last_gnss = r.stamp
        else:
            r.last_ndt = r.stamp

    def _sample(self) -> None:
        """A row of the "filter" series (SAMPLE_COLUMNS) at the filter's time, the next one SAMPLE_PERIOD_S later.

        Its seconds since each correction are the sawtooth's envelope: the time since the last correction or, when
        longer, the gap that correction closed. Steady, that is the corrections' period (0.2 s for 5 Hz fixes); in an
        outage it climbs with the time since, until a correction comes and the next closes a short gap. The sawtooth
        itself, sampled at 10 Hz, would alias into zigzags between 0.1 and 0.2 s."""
        r = self._r
        since = self._seconds_since()
        held = {key: max(value, r.closed_gap.get(key, 0.0)) for key, value in since.items()}
        r.samples.append(r.stamp, *r.filter.x.accel_bias, *r.filter.x.gyro_bias, held["gnss"], held["ndt"])
        r.next_sample = r.stamp + SAMPLE_PERIOD_S

    def _seconds_since(self) -> dict[str, float]:
        """Filter seconds since the last fused correction of each source ("gnss", "ndt"), from the filter's start
        when none came yet (0 before it)."""
        r = self._r
        now = r.stamp if r.stamp is not None else 0.0
        since = {}
        for key, last in (("ndt", r.last_ndt), ("gnss", r.last_gnss)):
            ref = last if last is not None else r.started_at
            since[key] = float(now - ref) if ref is not None else 0.0
        return since

    def _series(self) -> dict[str, Record]:
        """Copies of the records for `state().series`: O(chunk) each (Record shares its sealed rows)."""
        r = self._r
        return {"gnss": copy.deepcopy(r.gnss), "ndt": copy.deepcopy(r.ndt), "filter": copy.deepcopy(r.samples)}

    def _drawables(self) -> dict[str, Any]:
        r = self._r
        out: dict[str, Any] = {}
        if r.cloud is not None:
            out["cloud"] = r.cloud
        if self.ndt is not None and r.filter is not None:  # the voxels the scans register against, as ndt3d draws
            out["ellipsoids"] = ellipsoids_near(self.ndt.ndt_map, r.filter.x.p)
        if len(r.gnss):
            table = r.gnss.table()  # read-only, rebuilt once per fix: views of it cost nothing per state()
            points = table[:, len(CORRECTION_COLUMNS) :]
            accepted = table[-GNSS_MARKERS:, CORRECTION_COLUMNS.index("accepted")]
            out["markers"] = {"points": points[-GNSS_MARKERS:], "values": accepted}
            out["track"] = {"points": points}
        return out

    def _build_ndt(self, params: Fusion3dParams) -> None:
        """The NDT voxel map, built once (again only when ndt_resolution changes); None without a map."""
        if self._map_points is None:
            self.ndt = None
            return
        if self.ndt is None or self.ndt.resolution != params.ndt_resolution:
            self.ndt = NdtCorrector(self._map_points, params.ndt_resolution, params.ndt_max_iterations,
                                    params.ndt_min_score, params.ndt_independent_points, params.ndt_neighbours)  # fmt: skip
        self.ndt.configure(params.ndt_max_iterations, params.ndt_min_score, params.ndt_independent_points,
                           params.ndt_neighbours, params.ndt_transformation_epsilon)  # fmt: skip

    def _scan_settings(self) -> ScanSettings:
        p = self.params
        return ScanSettings(p.ndt_min_range, p.ndt_max_range, p.ndt_scan_leaf_size, p.ndt_scan_points, p.ndt_deskew)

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
        points = prepare_scan(cloud, mount, self._scan_settings(), r.rng, None)
        found = self.ndt.yaw_sweep(points, *origin, p.yaw_sweep_count) if len(points) >= MIN_SCAN_POINTS else None
        if found is None:
            r.counters["yaw_sweeps_failed"] += 1
            return
        init.set_yaw(found[0], "ndt_yaw_sweep")
        self._try_start(init)

    def _reseed(self, x: float, y: float, yaw: float) -> None:
        """Move a running filter's base_link to (x, y, yaw): the state turned about the world's z (velocity with it)
        and shifted; the position and yaw covariance reset to initial_position_std / initial_yaw_std, uncorrelated."""
        r, p = self._r, self.params
        f = r.filter
        position, orientation, _ = self._base_pose()
        turn = quaternion_from_rpy(0.0, 0.0, yaw - float(rpy_from_quaternion(orientation)[2]))
        rz = rotation_matrix(turn)
        f.x.q = quaternion_multiply(turn, f.x.q)
        f.x.q /= np.linalg.norm(f.x.q)
        f.x.v = rz @ f.x.v
        # the IMU body moves with base_link about base_link's (new) position
        f.x.p = np.array([x, y, position[2]]) + rz @ (f.x.p - position)
        pos_yaw = [0, 1, 2, 8]  # dp and the local dtheta_z (~ yaw for a near-level IMU)
        f.P[pos_yaw, :] = 0.0
        f.P[:, pos_yaw] = 0.0
        f.P[DP, DP] = np.eye(3) * p.initial_position_std**2
        f.P[8, 8] = p.initial_yaw_std**2
        r.yaw_source = "initial_pose"
        r.counters["reseeds"] += 1
        r.level, r.message = "OK", f"re-seeded at x {x:.2f} y {y:.2f} yaw {yaw:.3f} (initial pose)"

    def _base_in_imu(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_ib, q_ib): base_link in the IMU frame, the inverse of the mount."""
        t_bi, q_bi = self._r.mount
        q_ib = quaternion_conjugate(q_bi)
        return -quaternion_rotate(q_ib, t_bi), q_ib

    @staticmethod
    def _param_datum(p: Fusion3dParams) -> Datum:
        return Datum(p.datum_latitude, p.datum_longitude, p.datum_altitude)

    def _mount(self, frame: str | None) -> tuple[np.ndarray, np.ndarray]:
        """(t, q) base_link <- imu: from TF when the log has it, else the imu_mount_* parameters."""
        p = self.params
        frame = p.imu_frame_id or frame
        if frame:
            try:
                return self.tf.lookup(p.base_frame_id, frame, None)
            except TransformError:
                pass
        rotation = quaternion_from_rpy(p.imu_mount_roll, p.imu_mount_pitch, p.imu_mount_yaw)
        return np.array([p.imu_mount_x, p.imu_mount_y, p.imu_mount_z]), rotation

    def _antenna_in_base(self, frame: str) -> np.ndarray:
        """The antenna in base_link: TF base_link <- antenna frame, else the gnss_antenna_* parameters."""
        p = self.params
        if frame:
            try:
                return self.tf.lookup(p.base_frame_id, frame, None)[0]
            except TransformError:
                pass
        return np.array([p.gnss_antenna_x, p.gnss_antenna_y, p.gnss_antenna_z])

    def _antenna_in_imu(self, frame: str) -> np.ndarray:
        """The antenna's lever arm in the IMU body: R_bi^T (l_base - t_bi)."""
        t_bi, q_bi = self._r.mount
        return quaternion_rotate(quaternion_conjugate(q_bi), self._antenna_in_base(frame) - t_bi)

    def _initializer(self, imu_frame: str | None) -> Initializer:
        r, p = self._r, self.params
        if r.initializer is None:
            r.mount = self._mount(imu_frame)
            lever_base = np.array([p.gnss_antenna_x, p.gnss_antenna_y, p.gnss_antenna_z])
            still = StillSettings(p.still_window, p.still_accel_std_max, p.still_gyro_std_max)
            r.initializer = Initializer(r.mount[1], still, lever_base, p.yaw_track_min_distance, p.yaw_track_max_turn)
            if self._pending_pose is not None:
                r.initializer.set_initial_pose(*self._pending_pose)
        return r.initializer

    def _try_start(self, init: Initializer) -> None:
        start = init.result()
        if start is None:
            self._r.message = init.waiting_for()
            return
        self._start(start)

    def _start(self, start: InitialState) -> None:
        r, p = self._r, self.params
        t_bi, q_bi = self._r.mount
        # The IMU body's pose from base_link's: p_i = p_b + R_wb t_bi, q_wi = q_wb q_bi.
        p_i, q_i = body_pose_of(NominalState(p=start.position, q=start.orientation), t_bi, q_bi)
        state = NominalState(p=p_i, v=start.velocity, q=q_i, gyro_bias=start.gyro_bias)
        sd = np.zeros(ERROR_DIM)
        sd[DP] = p.initial_position_std
        # A velocity from the GNSS track comes with its own std (a zero guess takes initial_velocity_std).
        sd[DV] = p.initial_velocity_std if start.velocity_std is None else start.velocity_std
        # Local dtheta of the IMU ~ base_link's roll, pitch, yaw errors for a near-level mount (first order).
        yaw_std = p.initial_yaw_std if start.yaw_std is None else max(start.yaw_std, 1e-3)
        sd[DTH] = [p.initial_roll_pitch_std, p.initial_roll_pitch_std, yaw_std]
        sd[DAB] = p.initial_accel_bias_std
        sd[DWB] = p.initial_gyro_bias_std
        covariance = np.diag(sd**2)
        if start.position_covariance is not None:  # the fix the position came from
            covariance[DP, DP] = start.position_covariance
        r.filter = Eskf(state, covariance, _noise(p), p.gravity)
        r.stamp, r.yaw_source, r.started_at = start.stamp, start.yaw_source, start.stamp
        r.level, r.message = "OK", f"started: yaw from {start.yaw_source}, position from {start.position_source}"

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """base_link's (position, orientation, (6, 6) ROS-order covariance) from the IMU state and the mount.

        p_b = p + R t_ib, q_b = q q_ib with (t_ib, q_ib) the base in the IMU; dp_b = dp - R [t_ib]x dtheta and the
        world-axes rotation error R dtheta (q Exp(dtheta) = Exp(R dtheta) q, Solà eq. 186).
        """
        f = self._r.filter
        t_ib, q_ib = self._base_in_imu()
        position, orientation = body_pose_of(f.x, t_ib, q_ib)
        rot = rotation_matrix(f.x.q)
        j = np.zeros((6, ERROR_DIM))
        j[0:3, DP] = np.eye(3)
        j[0:3, DTH] = -rot @ skew(t_ib)
        j[3:6, DTH] = rot
        cov = j @ f.P @ j.T
        return position, orientation, 0.5 * (cov + cov.T)

    def _map_to_odom(self, position: np.ndarray, yaw: float) -> np.ndarray | None:
        """map -> odom (x y yaw) so that map -> odom -> base is the estimate; None with map_to_base_fallback and no
        odom -> base_link TF: map -> base_link is then the reported pose (or a warning without the fallback)."""
        p, r = self.params, self._r
        try:
            odom_base = self.tf.lookup_pose2d(p.odom_frame_id, p.base_frame_id, r.stamp)
        except TransformError:
            return None
        return compose(np.array([position[0], position[1], yaw]), inverse(odom_base))


_COUNTERS = (
    "imu_samples",
    "imu_out_of_order",
    "imu_gaps",
    "gnss_fixes",
    "gnss_refused",
    "gnss_rejected",
    "gnss_fused",
    "gnss_before_imu",
    "gnss_lockout_resets",
    "clouds",
    "clouds_without_map",
    "cloud_tf_failures",
    "ndt_empty",
    "ndt_registrations",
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
FUSION_VALUE_KEYS = (
    "imu_rate_hz",
    "imu_gaps_total",
    "seconds_since_ndt_correction",
    "seconds_since_gnss_correction",
    "ndt_rejected_total",
    "gnss_rejected_total",
    "covariance_trace_position",
    "tf_child_frame",
    "map_to_base_fallback_active",
    "yaw_source",
)


def _noise(p: Fusion3dParams) -> ImuNoise:
    return ImuNoise(
        p.accel_noise_density, p.gyro_noise_density, p.accel_bias_random_walk, p.gyro_bias_random_walk, p.gyro_turn_std,
        p.accel_turn_std,
    )  # fmt: skip

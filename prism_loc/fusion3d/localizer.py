"""Fusion3dLocalizer: the ESKF over IMU and GNSS as a `prism_loc.backend.Estimator` (NDT registration comes next).

One IMU sample: mount (TF base_link <- imu frame, else the imu_mount_* parameters) -> before the first state, the
initializer (still window, yaw source) -> after it, one ESKF propagation over [previous stamp, stamp] with the mean of
the two samples (trapezoid in the measurements, mid-point in the rotation: eskf.py).
One NavSatFix: ENU around the datum (gnss.py) -> antenna lever arm in the IMU body -> chi-square-gated point update
(measurements.point_measurement). The filter's body is the IMU; base_link's pose is composed from it for the output.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import PLANAR_ROWS, EstimatorState, UpdateResult
from prism_loc.errors import UserError
from prism_loc.fusion3d.eskf import DAB, DP, DTH, DV, DWB, ERROR_DIM, Eskf, ImuNoise, NominalState
from prism_loc.fusion3d.gnss import Datum, convert_fix
from prism_loc.fusion3d.initialization import Initializer, InitialState, StillSettings
from prism_loc.fusion3d.measurements import body_pose_of, point_measurement
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import quaternion_from_rpy, rotation_matrix, rpy_from_quaternion, skew
from prism_loc.geometry import compose, inverse, quaternion_conjugate, quaternion_rotate
from prism_loc.messages import Imu, LaserScan, NavSatFix, Odometry, PointCloud, Transform
from prism_loc.tf_buffer import TfBuffer, TransformError

NDT_NOT_WIRED = "point clouds are not fused yet: NDT registration is not wired into fusion3d"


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


class Fusion3dLocalizer:
    name: ClassVar[str] = "fusion3d"
    Params: ClassVar[type] = Fusion3dParams
    map_kind: ClassVar[str] = "point_cloud"
    inputs: ClassVar[tuple[str, ...]] = ("imu", "gnss", "points")
    capabilities: ClassVar[frozenset] = frozenset()
    map_required: ClassVar[bool] = False  # without a map: IMU + GNSS only (no NDT corrections)

    def __init__(self, params: Fusion3dParams, cloud_map: Any = None, seed: int = 0) -> None:
        if not isinstance(params, Fusion3dParams):
            raise UserError(f"fusion3d: expected Fusion3dParams, got {type(params).__name__}")
        self.params = params
        self.cloud_map = cloud_map  # for NDT registration, not used yet
        self.tf = TfBuffer()
        self._r = _Run(counters=dict.fromkeys(_COUNTERS, 0.0))
        self._r.datum = None if params.datum_from_first_fix else self._param_datum(params)
        self._pending_pose: tuple[np.ndarray, np.ndarray] | None = None

    # -- the Estimator protocol ----------------------------------------------------------------------------

    def set_params(self, params: Fusion3dParams) -> None:
        """Noise and gate changes apply at the next sample; mount, datum and still settings at the next start."""
        if not isinstance(params, Fusion3dParams):
            raise UserError(f"fusion3d: expected Fusion3dParams, got {type(params).__name__}")
        self.params = params
        if self._r.filter is not None:
            self._r.filter.noise = _noise(params)

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """A planar x y yaw (z = 0); roll and pitch come from gravity. A running filter restarts from it."""
        pose = np.asarray(pose, dtype=float)
        position = np.array([pose[0], pose[1], 0.0])
        orientation = quaternion_from_rpy(0.0, 0.0, float(pose[2]))
        self._r.filter = None
        self._r.initializer = None
        self._pending_pose = (position, orientation)

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.tf.add(transform, static)

    def add_odometry(self, odometry: Odometry) -> None:
        return None  # wheel odometry is not fused (yet)

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        return None  # a 3D backend

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        self._r.counters["clouds_ignored"] += 1
        self._r.message = NDT_NOT_WIRED if self._r.filter is not None else self._r.message
        return None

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
        dt = stamp - r.imu_stamp
        if dt > p.imu_max_dt:
            r.counters["imu_gaps"] += 1
            r.level, r.message = "WARN", f"IMU gap of {dt:.3f} s at {stamp:.3f} s (> imu_max_dt): not integrated"
        else:
            prev_accel, prev_gyro = r.imu_sample
            r.filter.propagate(0.5 * (prev_accel + accel), 0.5 * (prev_gyro + gyro), dt)
        r.imu_stamp, r.imu_sample, r.stamp = stamp, (accel, gyro), stamp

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
        m = point_measurement(r.filter.x, lever, out.fix.position, out.fix.covariance)
        outcome = r.filter.update(m.residual, m.jacobian, m.noise, gate_probability=p.gate_probability)
        if not outcome.accepted:
            r.counters["gnss_rejected"] += 1
            r.level = "WARN"
            r.message = (
                f"GNSS fix at {msg.stamp:.3f} s rejected by the gate: Mahalanobis^2 "
                f"{outcome.gate.mahalanobis_squared:.1f} > {outcome.gate.threshold:.1f} (gate_probability)"
            )
            return None
        r.counters["gnss_fused"] += 1
        r.level, r.message = "OK", f"tracking (yaw from {r.yaw_source})"
        return self._result(float(msg.stamp), (time.perf_counter() - start) * 1e3)

    def snapshot(self) -> Any:
        return copy.deepcopy((self._r, self._pending_pose, self.params))

    def restore(self, snapshot: Any) -> None:
        self._r, self._pending_pose, self.params = copy.deepcopy(snapshot)

    def state(self) -> EstimatorState:
        r = self._r
        diagnostics = dict(r.counters)
        if r.filter is None:
            waiting = r.initializer.waiting_for() if r.initializer is not None else "waiting for IMU samples"
            return EstimatorState(stamp=r.stamp, initialized=False, message=waiting, diagnostics=diagnostics)
        position, orientation, cov6 = self._base_pose()
        yaw = float(rpy_from_quaternion(orientation)[2])
        map_to_odom = self._map_to_odom(position, yaw)
        level, message = r.level, r.message or f"tracking (yaw from {r.yaw_source})"
        if map_to_odom is None and not self.params.map_to_base_fallback:
            level = "WARN"
            message = f"no {self.params.odom_frame_id} -> {self.params.base_frame_id} TF and map_to_base_fallback off"
        diagnostics.update(
            gate_rejected=float(r.filter.rejected),
            cov_trace_xy=float(cov6[0, 0] + cov6[1, 1]),
            yaw_var=float(cov6[5, 5]),
            accel_bias_norm=float(np.linalg.norm(r.filter.x.accel_bias)),
            gyro_bias_norm=float(np.linalg.norm(r.filter.x.gyro_bias)),
        )
        return EstimatorState(
            stamp=r.stamp,
            initialized=True,
            pose=np.array([position[0], position[1], yaw]),
            covariance=cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(),
            position=position,
            orientation=orientation,
            pose_covariance=cov6,
            map_to_odom=map_to_odom,
            level=level,
            message=message,
            diagnostics=diagnostics,
        )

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
        sd[DV] = p.initial_velocity_std
        # Local dtheta of the IMU ~ base_link's roll, pitch, yaw errors for a near-level mount (first order).
        yaw_std = p.initial_yaw_std if start.yaw_std is None else max(start.yaw_std, 1e-3)
        sd[DTH] = [p.initial_roll_pitch_std, p.initial_roll_pitch_std, yaw_std]
        sd[DAB] = p.initial_accel_bias_std
        sd[DWB] = p.initial_gyro_bias_std
        covariance = np.diag(sd**2)
        if start.position_covariance is not None:  # the fix the position came from
            covariance[DP, DP] = start.position_covariance
        r.filter = Eskf(state, covariance, _noise(p), p.gravity)
        r.stamp, r.yaw_source = start.stamp, start.yaw_source
        r.level, r.message = "OK", f"started: yaw from {start.yaw_source}, position from {start.position_source}"

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """base_link's (position, orientation, (6, 6) ROS-order covariance) from the IMU state and the mount.

        p_b = p + R t_ib, q_b = q q_ib with (t_ib, q_ib) the base in the IMU; dp_b = dp - R [t_ib]x dtheta and the
        world-axes rotation error R dtheta (q Exp(dtheta) = Exp(R dtheta) q, Solà eq. 186).
        """
        f = self._r.filter
        t_bi, q_bi = self._r.mount
        q_ib = quaternion_conjugate(q_bi)
        t_ib = -quaternion_rotate(q_ib, t_bi)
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
    "clouds_ignored",
)


def _noise(p: Fusion3dParams) -> ImuNoise:
    return ImuNoise(p.accel_noise_density, p.gyro_noise_density, p.accel_bias_random_walk, p.gyro_bias_random_walk)

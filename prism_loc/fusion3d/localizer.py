"""Fusion3dLocalizer: the ESKF over IMU, GNSS and NDT registration as a `prism_loc.backend.Estimator`.

One IMU sample: mount (TF base_link <- imu frame, else the imu_mount_* parameters: frames.py) -> before the first
state, the initializer (still window, yaw source) and then the filter seeded from its result (start.py, seeding.py)
-> after it, one ESKF propagation over [previous stamp, stamp] with the mean of the two samples (trapezoid in the
measurements, mid-point in the rotation: eskf.py). The intervals wait in `Run.pending` until something reads the
filter (a correction, `state()`, a seed, new parameters) and are then propagated in one batch
(`run.propagated`, `Eskf.propagate_batch`, the numba kernel): the same numbers as one `propagate` per sample, at
1 / 50 of its cost. One NavSatFix: ENU around the datum (gnss.py) -> antenna lever arm in the IMU body ->
chi-square-gated point update (measurements.point_measurement; correct.py). The filter's body is the IMU;
base_link's pose is composed from it for the output. One PointCloud (with a map): deskewed with the IMU-propagated
twist, registered from the predicted pose (ndt_correction.py) -> a gated 6-DoF pose update of base_link
(measurements.pose_measurement; correct.py). Before the first state, without an initial pose, a cloud at the first
fix's position gives the yaw by an NDT yaw sweep (start.py). Both corrections pass the chi-square gate with a
lock-out guard (gated_update.py). The status and the values of `prism_loc_fusion: fusion` are in `state()`
(state_view.py, status.py); every correction's gate numbers and, every SAMPLE_PERIOD_S of filter time, the biases
and the seconds since each correction are kept in bounded `Record`s that the snapshot copies (corrections.py;
`state().series`, for plots over time). This file is the flow: which message goes where, and when.
"""

from __future__ import annotations

import copy
import time
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.cloud.raw_view import RAW_TF_TOLERANCE_S, raw_cloud
from prism_loc.errors import UserError
from prism_loc.fusion3d.correct import correct_with_cloud, correct_with_fix, usable_fix
from prism_loc.fusion3d.frames import antenna_in_base, lever_arm_in_imu
from prism_loc.fusion3d.gnss import Datum, datum_unset
from prism_loc.fusion3d.initialization import Initializer
from prism_loc.fusion3d.ndt_correction import NdtCorrector, corrector_for
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.relocalize import FusionRelocalization
from prism_loc.fusion3d.run import Run, propagated
from prism_loc.fusion3d.seeding import imu_noise, reseed
from prism_loc.fusion3d.start import initializer_of, register_before_start, try_start, yaw_sweep
from prism_loc.fusion3d.state_view import (
    estimator_state,
    fusion_status_values,
    map_to_odom_of,
    update_result,
)
from prism_loc.fusion3d.status import COUNTERS
from prism_loc.geometry import quaternion_from_rpy
from prism_loc.maps.pcd import PcdCloud
from prism_loc.messages import Imu, LaserScan, NavSatFix, Odometry, PointCloud, Transform
from prism_loc.tf_buffer import TfBuffer, TransformError

# robot_localization's navsat_transform takes the first fix as the datum when none is given (its `datum` parameter
# unset, wait_for_datum false): the world is then ENU at the start, which is right without a map and wrong with one.
FIRST_FIX_DATUM = "first fix (datum_latitude / datum_longitude not set; as robot_localization's navsat_transform)"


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
        self._r = Run(counters=dict.fromkeys(COUNTERS, 0.0), rng=np.random.default_rng(seed))
        self._r.refusals.window = params.refusal_window
        unset = datum_unset(params.datum_latitude, params.datum_longitude)
        if params.datum_from_first_fix or (unset and self.ndt is None):  # without a map any ENU origin will do
            self._r.datum_source = (
                "first fix (datum_from_first_fix)" if params.datum_from_first_fix else FIRST_FIX_DATUM
            )
        else:  # with a map an unset datum refuses every fix (correct.usable_fix): the map's origin is not the first fix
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
            propagated(self._r).noise = imu_noise(params)  # the intervals before the change with the old noise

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
            register_before_start(r, p, self.ndt, cloud, mount)
            if yaw_sweep(r, p, self.ndt, cloud, mount):
                self._try_start(r.initializer)
            return None
        if self._reloc.active:
            return None  # lost: the registrations from the filter's pose were refused for seconds
        propagated(r)
        start = time.perf_counter()
        if not correct_with_cloud(r, p, self.ndt, cloud, mount):
            return None
        c["update_ms"] = (time.perf_counter() - start) * 1e3
        return update_result(r, r.stamp, c["update_ms"])

    def add_imu(self, msg: Imu) -> None:
        r, p = self._r, self.params
        stamp = float(msg.stamp)
        accel = np.asarray(msg.linear_acceleration, dtype=float)
        gyro = np.asarray(msg.angular_velocity, dtype=float)
        r.counters["imu_samples"] += 1
        if r.filter is None:
            init = initializer_of(r, p, self.tf, msg.frame_id, self._pending_pose)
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
            r.pending.append((*r.imu_sample, accel, gyro, dt))  # the mid-points are taken in propagated()
        r.imu_stamp, r.imu_sample, r.stamp = stamp, (accel, gyro), stamp
        r.record.sample_if_due(stamp, r.filter.x)  # the biases only, which propagation does not change

    def add_gnss(self, msg: NavSatFix) -> UpdateResult | None:
        r, p = self._r, self.params
        r.counters["gnss_fixes"] += 1
        fix = usable_fix(r, p, msg)
        if fix is None:
            return None
        if r.filter is None:
            if r.initializer is None:  # no IMU sample yet: the mount is not known, the next fix will do
                r.counters["gnss_before_imu"] += 1
                return None
            r.initializer.add_fix(fix, antenna_in_base(self.tf, p, p.gnss_frame_id or msg.frame_id))
            self._try_start(r.initializer)
            return None
        propagated(r)
        start = time.perf_counter()
        lever = lever_arm_in_imu(antenna_in_base(self.tf, p, p.gnss_frame_id or msg.frame_id), r.mount)
        if not correct_with_fix(r, p, fix, lever, float(msg.stamp)):
            return None
        return update_result(r, r.stamp, (time.perf_counter() - start) * 1e3)

    def snapshot(self) -> Any:
        propagated(self._r)
        return copy.deepcopy((self._r, self._pending_pose, self.params, self._reloc.snapshot()))

    def restore(self, snapshot: Any) -> None:
        self._r, self._pending_pose, self.params, reloc = copy.deepcopy(snapshot)
        self._reloc.restore(reloc)
        self._raw_cloud = None  # the replay from the snapshot brings the next one

    def map_to_odom(self) -> np.ndarray | None:
        """`state().map_to_odom` without the drawables and series (the session asks after every update)."""
        propagated(self._r)
        return map_to_odom_of(self._r, self.params, self.tf)

    def state(self, drawn: bool = True) -> EstimatorState:
        propagated(self._r)
        state = estimator_state(self._r, self.params, self.tf, self.ndt, self._raw_cloud, drawn)
        self._reloc.fill_state(state)
        return state

    def status_state(self) -> EstimatorState:
        """`state()` without the drawables and series, which the status does not read (the session's diagnostics)."""
        return self.state(drawn=False)

    def fusion_values(self) -> dict[str, Any]:
        """The values of the `prism_loc_fusion: fusion` status (status.fusion_values). Seconds since a correction
        count from the filter's start when none came yet; the frames say what the published TF is."""
        propagated(self._r)
        return fusion_status_values(self._r, self.params, self.tf)

    def measurement_field(self) -> np.ndarray | None:
        return None

    # -- pieces ---------------------------------------------------------------------------------------------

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
            if r.initializer is not None:  # else the first IMU sample's initializer takes it (at rest: no velocity)
                r.initializer.set_initial_pose(*self._pending_pose)
                r.initializer.set_initial_velocity(self._reloc.committed_velocity)
                self._try_start(r.initializer)
            return
        self._reseed(x, y, yaw)
        r.yaw_source = "global localization"
        r.message = f"relocalized at x {x:.2f} y {y:.2f} yaw {yaw:.3f}"

    def _reseed(self, x: float, y: float, yaw: float) -> None:
        """Move a running filter's base_link to (x, y, yaw) (seeding.reseed)."""
        r = self._r
        reseed(propagated(r), r.mount, x, y, yaw, self.params)
        r.yaw_source = "initial_pose"
        r.counters["reseeds"] += 1
        r.level, r.message = "OK", f"re-seeded at x {x:.2f} y {y:.2f} yaw {yaw:.3f} (initial pose)"

    def _try_start(self, init: Initializer) -> None:
        """Start the filter (start.try_start); a start with the fix's position ends a running search."""
        start = try_start(self._r, self.params, init)
        if start is not None and start.position_source == "gnss":
            self._reloc.cancel()  # the fix gives the position, the NDT yaw sweep or the track the yaw

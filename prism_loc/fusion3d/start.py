"""fusion3d before its first state, over its `Run`: the initializer built at the first IMU sample (the mount from
TF, the still window, the antenna's lever arm, the yaw track), the clouds it is given (registered from the last
registration from a given pose; an NDT yaw sweep at the first fix's position without one) and the filter started
from its result (seeding.initial_filter)."""

from __future__ import annotations

import numpy as np

from prism_loc.fusion3d.frames import imu_mount
from prism_loc.fusion3d.initialization import Initializer, InitialState, StillSettings
from prism_loc.fusion3d.ndt_correction import MIN_SCAN_POINTS, NdtCorrector, ScanSettings, prepare_scan
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.run import Run
from prism_loc.fusion3d.seeding import initial_filter
from prism_loc.messages import PointCloud
from prism_loc.tf_buffer import TfBuffer

YAW_SWEEP_ATTEMPTS = 3  # clouds tried for the NDT yaw sweep before leaving yaw to the GNSS track


def initializer_of(
    r: Run, p: Fusion3dParams, tf: TfBuffer, imu_frame: str | None, pose: tuple[np.ndarray, np.ndarray] | None
) -> Initializer:
    """r.initializer, built (and r.mount fixed) at the first call; `pose`: an initial pose given before it."""
    if r.initializer is None:
        r.mount = imu_mount(tf, p, imu_frame)
        lever_base = np.array([p.gnss_antenna_x, p.gnss_antenna_y, p.gnss_antenna_z])
        still = StillSettings(p.still_window, p.still_accel_std_max, p.still_gyro_std_max)
        r.initializer = Initializer(r.mount[1], still, lever_base, p.yaw_track_min_distance, p.yaw_track_max_turn)
        if pose is not None:
            r.initializer.set_initial_pose(*pose)
    return r.initializer


def try_start(r: Run, p: Fusion3dParams, init: Initializer) -> InitialState | None:
    """Start the filter once the initializer has its state and return that state; until then say why not."""
    start = init.result()
    if start is None:
        r.message = init.waiting_for()
        return None
    r.filter = initial_filter(start, r.mount, p)
    r.stamp, r.yaw_source, r.record.started_at = start.stamp, start.yaw_source, start.stamp
    r.started_moving = start.moving
    bias = "gyro bias 0 (moving at the start)" if start.moving else "gyro bias from the still window"
    r.level, r.message = (
        "OK",
        f"started: yaw from {start.yaw_source}, position from {start.position_source}, {bias}",
    )
    return start


def register_before_start(
    r: Run, p: Fusion3dParams, ndt: NdtCorrector, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]
) -> None:
    """From a given pose: the cloud registered from the last registration (not deskewed: the motion is not known
    yet, and every sweep's skew is alike), for the initializer's stillness and velocity without GNSS
    (initialization.Initializer.add_registration)."""
    init = r.initializer
    start = None if init is None else init.registration_start()
    if start is None:
        return
    points = prepare_scan(cloud, mount, ScanSettings.of(p), r.rng, None)
    if len(points) < MIN_SCAN_POINTS:
        return
    found = ndt.register(points, start)
    r.counters["ndt_registrations_before_start"] += 1
    if not found.refusal:
        init.add_registration(float(cloud.stamp), found.registration.transform, found.covariance)


def yaw_sweep(
    r: Run, p: Fusion3dParams, ndt: NdtCorrector, cloud: PointCloud, mount: tuple[np.ndarray, np.ndarray]
) -> bool:
    """Without an initial pose: the yaw of the best NDT registration over yaw_sweep_count yaws at the fix's position
    (roll and pitch from gravity), given to the initializer; tried on YAW_SWEEP_ATTEMPTS clouds at most. True when
    it gave one (the caller then tries to start)."""
    init = r.initializer
    if init is None or p.yaw_sweep_count == 0 or r.sweeps >= YAW_SWEEP_ATTEMPTS:
        return False
    origin = init.sweep_origin()
    if origin is None:
        return False
    r.sweeps += 1
    points = prepare_scan(cloud, mount, ScanSettings.of(p), r.rng, None)
    found = ndt.yaw_sweep(points, *origin, p.yaw_sweep_count) if len(points) >= MIN_SCAN_POINTS else None
    if found is None:
        r.counters["yaw_sweeps_failed"] += 1
        return False
    init.set_yaw(found[0], "ndt_yaw_sweep")
    return True

"""Fusion3dLocalizer end to end on a synthetic drive: IMU (noisy, biased) + GNSS (noisy, one 3 m jump)."""

from __future__ import annotations

import numpy as np
import pymap3d

from prism_loc import params as P
from prism_loc.backend import EstimatorState
from prism_loc.fusion3d.eskf import STANDARD_GRAVITY
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import rotation_matrix
from prism_loc.geometry import quaternion_from_rpy, rpy_from_quaternion, wrap_angle
from prism_loc.messages import Imu, NavSatFix, PointCloud, Transform

DATUM = (35.681236, 139.767125, 40.0)  # Tokyo station
G = np.array([0.0, 0.0, -STANDARD_GRAVITY])
MOUNT_RPY = (0.05, -0.1, 0.3)  # IMU in base_link, given by /tf_static
MOUNT_T = np.array([0.3, 0.0, 0.4])
ANTENNA = np.array([-0.2, 0.1, 1.2])  # base_link -> gnss, /tf_static


def _truth(t: float):
    """Base pose, velocity, acceleration, yaw rate: still 2 s, straight at 0.5 m/s^2 to 6 s, then a 0.2 rad/s turn."""
    heading0 = np.radians(20.0)
    if t <= 2.0:
        return np.zeros(3), np.zeros(3), np.zeros(3), heading0, 0.0
    if t <= 6.0:
        s, v = 0.25 * (t - 2.0) ** 2, 0.5 * (t - 2.0)
        d = np.array([np.cos(heading0), np.sin(heading0), 0.0])
        return s * d, v * d, 0.5 * d, heading0, 0.0
    p6, _, _, _, _ = _truth(6.0)
    speed, w, tau = 2.0, 0.2, t - 6.0
    radius = speed / w
    yaw = heading0 + w * tau
    centre = p6 + radius * np.array([-np.sin(heading0), np.cos(heading0), 0.0])
    p = centre + radius * np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    v = speed * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    a = speed * w * np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return p, v, a, yaw, w


def _run(localizer, duration=30.0, seed=11, noise=1.0):
    rng = np.random.default_rng(seed)
    q_bi = quaternion_from_rpy(*MOUNT_RPY)
    r_bi = rotation_matrix(q_bi)
    localizer.add_transform(Transform(0.0, "base_link", "imu", MOUNT_T, q_bi), static=True)
    localizer.add_transform(Transform(0.0, "base_link", "gnss", ANTENNA, np.array([0, 0, 0, 1.0])), static=True)
    gyro_bias = np.array([0.002, -0.003, 0.004])  # rad/s
    results = []
    for k in range(round(duration * 100) + 1):  # IMU at 100 Hz
        t = k * 0.01
        _, _, a, yaw, w = _truth(t)
        r_wb = rotation_matrix(quaternion_from_rpy(0.0, 0.0, yaw))
        omega_b = np.array([0.0, 0.0, w])
        # The IMU at lever arm MOUNT_T: a_imu = a + w x (w x t) in the world (no angular acceleration but at 6 s).
        a_imu = a + r_wb @ np.cross(omega_b, np.cross(omega_b, MOUNT_T))
        accel = r_bi.T @ r_wb.T @ (a_imu - G) + noise * rng.normal(0.0, 0.02, 3)
        gyro = r_bi.T @ omega_b + gyro_bias + noise * rng.normal(0.0, 0.002, 3)
        localizer.add_imu(Imu(t, "imu", np.array([0, 0, 0, 1.0]), gyro, accel))
        if k % 10 == 0:  # GNSS at 10 Hz, 3 cm noise, a 3 m jump at 20 s
            p, _, _, yaw, _ = _truth(t)
            enu = p + rotation_matrix(quaternion_from_rpy(0.0, 0.0, yaw)) @ ANTENNA + noise * rng.normal(0.0, 0.03, 3)
            if k == 2000:
                enu = enu + np.array([3.0, 0.0, 0.0])
            lat, lon, alt = pymap3d.enu2geodetic(*enu, *DATUM)
            fix = NavSatFix(t, "gnss", lat, lon, alt, 2, 1, np.diag([0.03**2] * 3), 2)
            results.append((t, localizer.add_gnss(fix), localizer.state().message))
    return results


def test_imu_gnss_drive_tracks_pose_and_rejects_the_jump():
    params = P.replace(
        Fusion3dParams(),
        datum_latitude=DATUM[0],
        datum_longitude=DATUM[1],
        datum_altitude=DATUM[2],
        imu_frame_id="imu",
        yaw_track_min_distance=3.0,
        # The simulated sensor's numbers: per-sample std 0.02 m/s^2 and 0.002 rad/s at 100 Hz are densities
        # 0.002 m/s^2/sqrt(Hz) and 0.0002 rad/s/sqrt(Hz); a 2 s still window knows the gyro bias to ~1.4e-4 rad/s.
        accel_noise_density=0.002,
        gyro_noise_density=0.0002,
        initial_gyro_bias_std=0.0005,
    )
    loc = Fusion3dLocalizer(params)
    results = _run(loc)
    state: EstimatorState = loc.state()
    assert state.initialized and "gnss_track" in state.message
    p, _, _, yaw, _ = _truth(30.0)
    # Bounds: 3 cm GNSS noise at 10 Hz over the final turn; position within 10 cm, yaw within 1 deg (yaw is
    # observable through the turn's acceleration and the lever arm; the track gave it to < 1 deg at the start).
    assert np.linalg.norm(state.position - p) < 0.1
    assert abs(np.degrees(wrap_angle(rpy_from_quaternion(state.orientation)[2] - yaw))) < 1.0
    assert np.max(np.abs(rpy_from_quaternion(state.orientation)[:2])) < np.radians(1.0)
    jump = [(result, message) for t, result, message in results if abs(t - 20.0) < 1e-9]
    assert jump[0][0] is None and "rejected by the gate" in jump[0][1]
    # Besides the jump: a consistent filter refuses 1 in 1000 good fixes at gate_probability 0.999, ~0.25 here;
    # more than 2 (probability ~0.2 %) would mean it is overconfident.
    assert 1.0 <= state.diagnostics["gnss_rejected"] <= 3.0
    fused = [r for _, r, _ in results if r is not None]
    assert len(fused) == state.diagnostics["gnss_fused"] > 200
    assert state.pose_covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(state.pose_covariance) > 0)
    assert state.map_to_odom is None  # no odom TF: map -> base_link directly (map_to_base_fallback)
    # The gyro bias was learned (through the z rate in the turn at least): within 1 mrad/s of the truth in z_imu.
    true_bias_norm = np.linalg.norm([0.002, -0.003, 0.004])
    assert abs(state.diagnostics["gyro_bias_norm"] - true_bias_norm) < 0.002


def test_snapshot_restore_is_bit_identical_and_clouds_without_a_map_are_counted():
    params = P.replace(Fusion3dParams(), datum_latitude=DATUM[0], datum_longitude=DATUM[1], datum_altitude=DATUM[2])
    loc = Fusion3dLocalizer(params)
    loc.set_initial_pose(0.0, np.array([0.0, 0.0, np.radians(20.0)]), np.eye(3))
    _run(loc, duration=3.0)
    assert loc.state().initialized and "initial_pose" in loc.state().message
    snap = loc.snapshot()
    p, _, _, yaw, _ = _truth(3.0)  # the antenna where it is, 5 cm off: an accepted fix
    enu = p + rotation_matrix(quaternion_from_rpy(0.0, 0.0, yaw)) @ ANTENNA + np.array([0.05, 0.0, 0.0])
    fix = NavSatFix(3.0, "gnss", *pymap3d.enu2geodetic(*enu, *DATUM), 2, 1, np.eye(3) * 1e-3, 2)
    first = loc.add_gnss(fix)
    loc.restore(snap)
    second = loc.add_gnss(fix)
    assert first is not None
    assert np.array_equal(first.position, second.position) and np.array_equal(
        first.pose_covariance, second.pose_covariance
    )
    cloud = PointCloud(3.2, "lidar", np.zeros((10, 3), dtype=np.float32))
    assert loc.add_point_cloud(cloud) is None and loc.state().diagnostics["clouds_without_map"] == 1

"""fusion3d's NDT side: registration of a simulate3d scan, the Euler -> local covariance, the gate's lock-out guard.

The scan and its truth come from the bundled sample (maps/sample3d, seed 0): a sweep taken during the first second,
while the robot stands still, so it has no motion distortion and /ground_truth is its exact pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pymap3d
import pytest
from scipy.spatial.transform import Rotation

from prism_loc import params as P
from prism_loc.cloud import ConstantTwist, deskew, preprocess
from prism_loc.fusion3d.eskf import STANDARD_GRAVITY
from prism_loc.fusion3d.gate import LockoutGuard
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.ndt_correction import (
    NdtCorrector,
    deskew_covariance,
    euler_rate_matrix,
    local_covariance,
    rpy_of,
    sweep_time,
)
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import exp_matrix, log_quaternion
from prism_loc.geometry import quaternion_to_matrix
from prism_loc.io.log_reader import open_log
from prism_loc.maps.pcd import read_pcd
from prism_loc.messages import Imu, NavSatFix, PointCloud
from prism_loc.ndt import pose_matrix

SAMPLE = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
DATUM = (48.2629, 11.6681, 480.0)


@pytest.fixture(scope="module")
def still_scan():
    """(map xyz, scan points in base_link (K, 3), truth map <- base_link (4, 4)) of the sample's sweep at 0.5 s."""
    mounts, scans, truth = {}, [], []
    with open_log(SAMPLE / "drive.mcap") as reader:
        mounts = {t.child_frame_id: t for t in reader.static_transforms()}
        for item in reader.messages(["/points", "/ground_truth"]):
            if item.topic == "/points" and len(scans) < 6:
                scans.append(item.msg)
            elif item.topic == "/ground_truth":
                truth.append(item.msg)
            if len(scans) == 6 and truth[-1].stamp > scans[-1].stamp:
                break
    scan = scans[5]  # 0.5 s after the start: the robot stands still until 1 s
    pose = min(truth, key=lambda m: abs(m.stamp - scan.stamp))
    assert abs(pose.stamp - scan.stamp) < 1e-6
    lidar = mounts[scan.frame_id]
    base = np.asarray(scan.xyz, float) @ quaternion_to_matrix(lidar.rotation).T + lidar.translation
    base = base[preprocess(base, min_range=1.0, leaf_size=0.5)]
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = quaternion_to_matrix(pose.orientation), pose.position
    return read_pcd(SAMPLE / "map.pcd").xyz, base, t


@pytest.mark.parametrize("neighbours", [7, 27])
def test_registration_recovers_the_known_pose_of_a_still_scan(still_scan, neighbours):
    map_xyz, points, truth = still_scan
    ndt = NdtCorrector(map_xyz, 1.0, 35, 0.3, 100.0, neighbours)
    # Start 0.3 m and 3 deg away from the truth, in every axis.
    start = truth @ pose_matrix(np.array([0.2, -0.15, 0.15, np.radians(2), np.radians(-2), np.radians(3)]))
    found = ndt.register(points, start)
    error = np.linalg.inv(truth) @ found.registration.transform
    angle = np.degrees(np.arccos(np.clip((np.trace(error[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    # Issue 13: within 1 cm and 0.1 deg (measured: 1-2 mm, 0.02-0.03 deg; the map's points carry 1.5 cm noise)
    assert found.refusal == "" and found.registration.converged
    assert np.linalg.norm(error[:3, 3]) < 0.01 and angle < 0.1, (error[:3, 3], angle)
    assert found.score_per_point > 0.3
    values = ndt.point_values(found.registration.transform, points)
    assert values.shape == (len(points),) and 0.0 <= values.min() and values.max() <= 1.0 and values.mean() > 0.3
    # The scaled covariance: N / ndt_independent_points times the Hessian's, in position + local rotation
    assert np.all(np.linalg.eigvalsh(found.covariance) > 0.0)
    assert np.all(np.sqrt(np.diag(found.covariance)[:3]) < 0.05)


def test_a_far_start_is_refused_or_scores_low(still_scan):
    map_xyz, points, truth = still_scan
    ndt = NdtCorrector(map_xyz, 1.0, 5, 0.3, 100.0)
    far = truth @ pose_matrix(np.array([6.0, 4.0, 0.0, 0.0, 0.0, 2.5]))
    found = ndt.register(points, far)
    error = np.linalg.norm((np.linalg.inv(truth) @ found.registration.transform)[:3, 3])
    assert found.refusal or error < 0.05  # 5 iterations from 7 m and 143 deg: not converged, or (unlikely) right


def test_yaw_sweep_finds_the_heading(still_scan):
    map_xyz, points, truth = still_scan
    ndt = NdtCorrector(map_xyz, 1.0, 35, 0.3, 100.0)
    roll, pitch, yaw = rpy_of(truth[:3, :3])
    found = ndt.yaw_sweep(points, truth[:3, 3] + np.array([0.15, -0.1, 0.0]), roll, pitch, 16)
    assert found is not None
    assert abs(np.angle(np.exp(1j * (found[0] - yaw)))) < np.radians(0.5)


def test_euler_covariance_becomes_the_local_rotation_vectors_by_finite_differences():
    rpy = np.array([0.2, -0.3, 1.1])
    r0 = pose_matrix(np.array([0, 0, 0, *rpy]))[:3, :3]
    eps = 1e-6
    numeric = np.zeros((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        r1 = pose_matrix(np.array([0, 0, 0, *(rpy + d)]))[:3, :3]
        # local: R(rpy + d) = R(rpy) Exp(e); e by the log of R0^T R1
        rel = r0.T @ r1
        numeric[:, k] = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / (2 * eps)
    np.testing.assert_allclose(euler_rate_matrix(rpy[0], rpy[1]), numeric, atol=1e-6)
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    local = local_covariance(rpy, cov)
    np.testing.assert_allclose(local[3:, 3:], numeric @ cov[3:, 3:] @ numeric.T, atol=1e-12)
    np.testing.assert_array_equal(local[:3, :3], cov[:3, :3])
    assert np.allclose(exp_matrix(np.zeros(3)), np.eye(3)) and np.allclose(log_quaternion(np.array([0, 0, 0, 1.0])), 0)


def test_lockout_guard_counts_consecutive_rejections_per_source():
    guard = LockoutGuard()
    for _ in range(3):
        guard.record("gnss", False)
    guard.record("ndt", False)
    assert guard.due("gnss", 3) and not guard.due("ndt", 3)
    guard.record("gnss", True, forced=True)
    assert not guard.due("gnss", 3) and guard.forced == {"gnss": 1}


def _fix(t: float, east: float) -> NavSatFix:
    lat, lon, alt = pymap3d.enu2geodetic(east, 0.0, 0.0, *DATUM)
    return NavSatFix(t, "gnss", lat, lon, alt, 2, 1, np.diag([0.02**2] * 3), 2)


def test_after_n_rejections_the_next_fix_is_fused_ungated_and_the_filter_follows():
    """A still robot whose fixes move 3 m east at 3 s (as if the filter had drifted 3 m): gate_lockout_rejections
    fixes are refused, the next one is fused ungated with the position uncertainty widened, and later ones pass."""
    params = P.replace(
        Fusion3dParams(), datum_latitude=DATUM[0], datum_longitude=DATUM[1], datum_altitude=DATUM[2],
        gate_lockout_rejections=5,
    )  # fmt: skip
    loc = Fusion3dLocalizer(params)
    loc.set_initial_pose(0.0, np.zeros(3), np.eye(3))
    accepted = []
    for k in range(601):  # 6 s of IMU at 100 Hz, fixes at 10 Hz
        t = k * 0.01
        loc.add_imu(Imu(t, "imu", np.array([0, 0, 0, 1.0]), np.zeros(3), np.array([0.0, 0.0, STANDARD_GRAVITY])))
        if k % 10 == 0 and loc.state().initialized:
            result = loc.add_gnss(_fix(t, 0.0 if t < 3.0 else 3.0))
            accepted.append((t, result is not None))
    state = loc.state()
    after = [a for t, a in accepted if t >= 3.0 - 1e-9]
    assert after[:5] == [False] * 5 and all(after[5:]), after
    assert state.diagnostics["gnss_rejected_total"] == 5 and state.diagnostics["gnss_lockout_resets"] == 1
    assert abs(state.position[0] - 3.0) < 0.05
    markers = state.drawables["markers"]
    assert markers["points"].shape == (len(accepted), 3) and markers["values"].tolist() == [
        float(a) for _, a in accepted
    ]


def test_a_cloud_without_a_map_is_counted_and_not_fused():
    loc = Fusion3dLocalizer(Fusion3dParams())
    assert loc.add_point_cloud(PointCloud(0.0, "lidar", np.zeros((10, 3), dtype=np.float32))) is None
    assert loc.state().diagnostics["clouds_without_map"] == 1


def test_a_sweep_deskewed_with_a_wrong_rate_registers_off_by_the_mean_time_as_deskew_covariance_says(still_scan):
    """The deskew term of the registration's covariance (ndt_correction.deskew_covariance): the still sweep given a
    spinning lidar's point times (azimuth over 0.1 s) and deskewed with a body rate off by dw, as one noisy gyro
    sample does, is registered rotated by about -t_mean dw: the first-order rigid move the term takes (on the 3D
    matrix the registrations' roll and pitch errors are -0.8 to -1.0 x t_mean dw, correlation 0.87-0.98 with the
    deskew's gyro error)."""
    map_xyz, points, truth = still_scan
    ndt = NdtCorrector(map_xyz, 1.0, 35, 0.3, 100.0)
    times = (np.arctan2(points[:, 1], points[:, 0]) + np.pi) / (2.0 * np.pi) * 0.1  # s, 0 .. 0.1 over a turn
    mean_time = float(times.mean())
    base = ndt.register(points, truth)
    for dw in (np.array([0.03, 0.0, 0.0]), np.array([0.0, -0.03, 0.0]), np.array([0.0, 0.0, 0.03])):
        skewed = deskew(points, times, ConstantTwist(np.zeros(3), dw), 0.0)
        found = ndt.register(skewed, truth)
        rel = base.registration.transform[:3, :3].T @ found.registration.transform[:3, :3]
        rotation = Rotation.from_matrix(rel).as_rotvec()
        k = int(np.flatnonzero(dw)[0])
        ratio = rotation / (mean_time * dw[k])
        # -0.90 to -1.13 on the rate's axis (1.4 mrad for 0.03 rad/s), up to 0.36 of it on another (measured)
        assert -1.25 < ratio[k] < -0.8 and np.all(np.abs(np.delete(ratio, k)) < 0.45), ratio
    twist_cov = np.diag([1e-4, 2e-4, 3e-4, 4e-4, 5e-4, 6e-4])
    d = deskew_covariance(twist_cov, mean_time)
    np.testing.assert_allclose(d, mean_time**2 * twist_cov, rtol=0, atol=0)
    with_term = ndt.register(points, truth, d)
    # added in the registration's frames: position in the map (rotated from base_link), rotation local
    j = np.eye(6)
    j[:3, :3] = with_term.registration.transform[:3, :3]
    np.testing.assert_allclose(with_term.covariance - base.covariance, j @ d @ j.T, rtol=1e-9, atol=1e-15)


def test_the_sweep_time_is_the_points_mean_time_after_the_filter():
    cloud = PointCloud(10.0, "lidar", np.zeros((4, 3), dtype=np.float32), time=np.array([0.0, 0.02, 0.06, 0.08]))
    assert sweep_time(cloud, 0.004) == pytest.approx(0.044)
    assert sweep_time(PointCloud(10.0, "lidar", np.zeros((4, 3), dtype=np.float32)), 0.004) == 0.004

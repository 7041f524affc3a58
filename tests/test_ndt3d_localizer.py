"""Ndt3dLocalizer end to end on the synthetic 3D world of tests/ndt3d_world.py: accuracy over a 10 s drive up a
ramp, determinism, snapshot / restore, the update gates, TF failures, and what state() reports."""

from __future__ import annotations

import numpy as np
import pytest
from ndt3d_world import drive, lidar_sweep, mount_transform, sample_map, trajectory

from prism_loc.geometry import wrap_angle
from prism_loc.mcl.filter import WAITING_MESSAGE
from prism_loc.messages import Odometry
from prism_loc.ndt3d import Ndt3dLocalizer, Ndt3dParams

SEED_COV = np.diag([0.1**2, 0.1**2, 0.05**2])  # m^2, m^2, rad^2: "seeded at the start", a user's click


@pytest.fixture(scope="module")
def world_map() -> np.ndarray:
    return sample_map(100.0, np.random.default_rng(1))  # ~100,000 points, 100 per m^2 of visible surface


def _seeded(world_map, seed=3, **changes) -> Ndt3dLocalizer:
    loc = Ndt3dLocalizer(Ndt3dParams(**changes), world_map, seed=seed)
    start = trajectory(np.array([0.1]))[0]
    loc.add_transform(mount_transform(), static=True)
    loc.set_initial_pose(None, start + [0.05, -0.05, 0.02], SEED_COV)
    return loc


@pytest.fixture(scope="module")
def ten_second_drive(world_map):
    loc = _seeded(world_map)
    return loc, drive(loc, 10.0, seed=5)


def test_ten_second_drive_up_the_ramp_is_accurate(ten_second_drive):
    loc, results = ten_second_drive
    assert len(results) >= 30  # ~10 m driven, an update every 0.25 m (update_min_d), plus the forced first one
    pos = np.array([r.position for r, _ in results])
    truth = np.array([s.position for _, s in results])
    err3 = np.linalg.norm(pos - truth, axis=1)
    yaw_err = np.abs(wrap_angle(np.array([r.pose[2] - s.planar[2] for r, s in results])))
    on_ramp = (truth[:, 0] > 6.0) & (truth[:, 0] < 12.0)
    assert on_ramp.sum() >= 15 and truth[on_ramp, 2].max() > 0.5  # the drive climbs the 0.6 m ramp
    # Bounds of the brief (issue 9 sec. 4); measured with seeds 1-3: mean 0.035-0.045 m, max 0.08-0.11 m,
    # z <= 0.01 m, yaw <= 0.017 rad (the odometry drifts 2 % in scale and 0.02 rad/s in yaw).
    assert err3.mean() <= 0.08 and err3.max() <= 0.25
    assert np.abs(pos[on_ramp, 2] - truth[on_ramp, 2]).max() <= 0.10
    assert yaw_err.max() <= 0.03
    # the orientation is the ground's: on the ramp, heading ~+x, the nose is up by atan(0.1) (negative pitch)
    r, s = next((r, s) for r, s in results if 7.0 < s.position[0] < 11.0)
    q = r.orientation
    pitch = np.arcsin(np.clip(2.0 * (q[3] * q[1] - q[2] * q[0]), -1.0, 1.0))
    assert pitch == pytest.approx(-np.arctan(0.1), abs=0.01)
    assert r.pose_covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(r.pose_covariance) >= -1e-12)


def test_state_reports_full_pose_drawables_and_diagnostics(ten_second_drive):
    loc, results = ten_second_drive
    st = loc.state()
    assert st.level == "OK" and st.message == "tracking" and st.initialized
    assert st.position.shape == (3,) and st.orientation.shape == (4,) and st.pose_covariance.shape == (6, 6)
    np.testing.assert_allclose(np.linalg.norm(st.orientation), 1.0)
    assert st.particles.shape[1] == 3 and st.weights.sum() == pytest.approx(1.0) and st.scan_points is None
    cloud = st.drawables["cloud"]
    assert cloud["points"].shape == (Ndt3dParams().scan_points, 3) and cloud["points"].dtype == np.float32
    assert np.all((cloud["values"] >= 0.0) & (cloud["values"] <= 1.0)) and cloud["values"].mean() > 0.3
    ell = st.drawables["ellipsoids"]
    assert len(ell["means"]) > 100 and ell["covariances"].shape == (len(ell["means"]), 3, 3)
    assert np.all(np.hypot(*(ell["means"][:, :2] - st.position[:2]).T) <= 20.0)
    assert np.all((ell["values"] >= 0.0) & (ell["values"] <= 1.0))
    d = st.diagnostics
    for key in ("n_eff", "particles", "covariance_trace_xy", "covariance_yaw"):
        assert np.isfinite(d[key]), key
    assert d["input_rate_hz"] == pytest.approx(10.0)  # clouds every 0.1 s
    assert d["seconds_since_last_input"] == pytest.approx(0.0, abs=1e-9)  # the last input was a cloud's stamp
    assert 0.0 <= d["seconds_since_last_update"] <= 0.5
    assert loc.measurement_field() is None
    assert loc.add_scan(object()) is None


def test_same_seed_same_poses_bit_for_bit(world_map):
    runs = [[r.position for r, _ in drive(_seeded(world_map, seed=7), 3.0, seed=11)] for _ in range(2)]
    assert len(runs[0]) >= 8
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    other = [r.position for r, _ in drive(_seeded(world_map, seed=8), 3.0, seed=11)]
    assert not np.array_equal(np.array(runs[0]), np.array(other))  # the seed does reach the filter


def test_snapshot_then_restore_replays_identically(world_map):
    loc = _seeded(world_map, seed=2)
    drive(loc, 1.5, seed=4)
    snap = loc.snapshot()
    rng = np.random.default_rng(9)
    later = [lidar_sweep(t, rng) for t in (1.6, 1.9, 2.2)]

    def feed():
        out = []
        for k, sweep in enumerate(later):
            for t in np.arange(1.52 + 0.3 * k, 1.52 + 0.3 * (k + 1) - 1e-9, 0.02):
                loc.add_odometry(_odometry(t))
            out.append(loc.add_point_cloud(sweep.cloud))
        return out

    first = feed()
    loc.restore(snap)
    second = feed()
    assert sum(r is not None for r in first) >= 2
    for a, b in zip(first, second, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.position, b.position)
            np.testing.assert_array_equal(a.pose_covariance, b.pose_covariance)


def _odometry(t: float, frame: str = "odom") -> Odometry:
    p = trajectory(np.array([t]))[0]
    return Odometry(
        stamp=float(t), frame_id=frame, child_frame_id="base_link", position=np.array([p[0], p[1], 0.0]),
        orientation=np.array([0.0, 0.0, np.sin(p[2] / 2), np.cos(p[2] / 2)]), pose_covariance=np.zeros((6, 6)),
        linear_velocity=np.array([1.0, 0.0, 0.0]), angular_velocity=np.zeros(3), twist_covariance=np.zeros((6, 6)),
    )  # fmt: skip


def test_before_the_first_update_the_message_says_the_map_is_built(world_map):
    loc = Ndt3dLocalizer(Ndt3dParams(), world_map, seed=0)
    st = loc.state()
    assert st.message.startswith(f"ndt3d: NDT map built ({len(loc.ndt_map)} voxels)") and len(loc.ndt_map) > 500
    assert WAITING_MESSAGE in st.message and not st.initialized
    g = st.drawables["ground"]  # there before any pose, for click-to-seed: the ramp's top at x = 9 m is 0.3 m
    col, row = ((np.array([9.0, 8.0]) - g["origin"]) // g["cell"]).astype(int)
    assert g["heights"][row, col] == pytest.approx(0.1 * (g["origin"][0] + (col + 0.5) * g["cell"] - 6.0), abs=0.02)
    assert loc.add_point_cloud(lidar_sweep(0.1, np.random.default_rng(0)).cloud) is None  # no pose yet


def test_no_motion_no_update_and_the_first_update_is_forced(world_map):
    loc = _seeded(world_map)
    rng = np.random.default_rng(0)
    loc.add_odometry(_odometry(0.1))
    sweep = lidar_sweep(0.1, rng)
    assert loc.add_point_cloud(sweep.cloud) is not None  # forced: the first cloud after an initial pose
    before = loc.state().particles
    loc.add_odometry(_odometry(0.1 + 1e-3))  # 1 mm: below update_min_d
    assert loc.add_point_cloud(lidar_sweep(0.1 + 1e-3, rng).cloud) is None
    np.testing.assert_array_equal(loc.state().particles, before)
    assert loc.state().diagnostics["gated_clouds"] == 1


def test_a_cloud_without_tf_gives_no_update_and_a_warning(world_map):
    loc = Ndt3dLocalizer(Ndt3dParams(), world_map, seed=0)  # no base_link -> lidar mount
    start = trajectory(np.array([0.1]))[0]
    loc.set_initial_pose(None, start, SEED_COV)
    loc.add_odometry(_odometry(0.1))
    assert loc.add_point_cloud(lidar_sweep(0.1, np.random.default_rng(0)).cloud) is None
    st = loc.state()
    assert st.level == "WARN"
    assert "cloud at 0.100 s skipped: no TF" in st.message and "lidar" in st.message
    assert st.diagnostics["tf_failures"] == 1 and st.diagnostics["updates"] == 0

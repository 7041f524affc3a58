"""fusion3d initialisation (attitude from gravity, gyro bias, yaw sources) and the parameter spec."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.fusion3d.eskf import STANDARD_GRAVITY
from prism_loc.fusion3d.gnss import GnssPosition
from prism_loc.fusion3d.initialization import Initializer, StillSettings, roll_pitch_from_gravity
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import rotation_matrix
from prism_loc.geometry import quaternion_from_rpy, rpy_from_quaternion

UP = np.array([0.0, 0.0, STANDARD_GRAVITY])


def _still_specific_force(base_rpy, mount_q):
    """At rest: f_imu = R_wi^T [0, 0, g] with R_wi = R_wb R_bi."""
    r_wi = rotation_matrix(quaternion_from_rpy(*base_rpy)) @ rotation_matrix(mount_q)
    return r_wi.T @ UP


@pytest.mark.parametrize("base_rpy", [(0.0, 0.0, 0.0), (0.1, -0.2, 0.0), (-0.3, 0.25, 1.0)])
def test_still_imu_on_a_tilted_mount_gives_base_roll_pitch_from_gravity_exactly(base_rpy):
    mount = quaternion_from_rpy(0.2, -0.15, 1.2)  # IMU rolled, pitched and turned in base_link
    bias = np.array([0.003, -0.002, 0.001])  # rad/s
    init = Initializer(mount, StillSettings(window=1.0))
    init.set_initial_pose(np.array([1.0, 2.0, 0.0]), quaternion_from_rpy(0.0, 0.0, base_rpy[2]))
    f = _still_specific_force(base_rpy, mount)
    for k in range(201):  # 200 Hz, 1 s
        init.add_imu(k * 0.005, f, bias)
    result = init.result()
    assert result is not None and result.yaw_source == "initial_pose" and result.position_source == "initial_pose"
    # Exact (to rounding): at rest the mean specific force is gravity alone, whatever the mount.
    assert np.allclose(rpy_from_quaternion(result.orientation), base_rpy, atol=1e-12)
    assert np.allclose(result.gyro_bias, bias, atol=1e-15)
    # Without the mount rotated out, the IMU's own roll / pitch would be reported: that is off by ~0.2 rad.
    assert abs(roll_pitch_from_gravity(f)[0] - base_rpy[0]) > 0.05


def test_a_moving_imu_is_not_still():
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), StillSettings(window=1.0, accel_std_max=0.05))
    rng = np.random.default_rng(1)
    for k in range(400):
        init.add_imu(k * 0.005, UP + rng.normal(0.0, 0.3, 3), np.zeros(3))  # 0.3 m/s^2 vibration
    assert not init.attitude_ready and "stand still" in init.waiting_for()


def test_yaw_from_the_gnss_track_on_a_straight_drive_within_1_deg():
    """2 s still, then accelerate at 0.5 m/s^2 along 30 deg; fixes at 10 Hz with 2 cm noise."""
    heading = np.radians(30.0)
    q_wb = quaternion_from_rpy(0.0, 0.0, heading)
    direction = np.array([np.cos(heading), np.sin(heading), 0.0])
    rng = np.random.default_rng(5)
    lever = np.array([0.2, 0.0, 1.0])
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), antenna_lever_arm=lever, yaw_track_min_distance=5.0)
    start = np.array([100.0, 50.0, 0.0])
    result = None
    for k in range(0, 200 * 12):
        t = k * 0.005
        moving = t > 2.0
        accel_world = 0.5 * direction if moving else np.zeros(3)
        init.add_imu(t, rotation_matrix(q_wb).T @ (accel_world + UP), np.zeros(3))
        if k % 20 == 0:  # 10 Hz fixes
            s = 0.25 * max(t - 2.0, 0.0) ** 2
            antenna = start + s * direction + rotation_matrix(q_wb) @ lever + rng.normal(0.0, 0.02, 3)
            init.add_fix(GnssPosition(t, "gnss", antenna, np.eye(3) * 4e-4, 2, True))
            result = init.result()
            if result is not None:
                break
    assert result is not None and result.yaw_source == "gnss_track"
    yaw = rpy_from_quaternion(result.orientation)[2]
    assert abs(np.degrees(yaw - heading)) < 1.0
    # 5 m of travel at 0.5 m/s^2 takes ~4.5 s after the start: the track gave yaw then, not before.
    assert 6.0 < result.stamp < 7.0
    s_now = 0.25 * (result.stamp - 2.0) ** 2
    assert np.linalg.norm(result.position - (start + s_now * direction)) < 0.1


def test_caller_yaw_wins_over_the_track_and_needs_a_fix_for_position():
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]))
    for k in range(201):
        init.add_imu(k * 0.005, UP, np.zeros(3))
    assert "waiting for yaw" in init.waiting_for()
    init.set_yaw(0.7, "ndt_yaw_sweep")
    assert init.result() is None and "GNSS fix" in init.waiting_for()
    init.add_fix(GnssPosition(1.0, "gnss", np.array([3.0, 4.0, 5.0]), np.eye(3), 2, True))
    result = init.result()
    assert result.yaw_source == "caller: ndt_yaw_sweep" and result.position_source == "gnss"
    assert rpy_from_quaternion(result.orientation)[2] == pytest.approx(0.7, abs=1e-12)
    assert np.allclose(result.position, [3.0, 4.0, 5.0])


def test_a_given_yaw_refined_by_its_registrations_is_kept_when_a_fix_gives_the_position():
    """The pre-start registrations from a given pose 0.1 rad off found the yaw; a fix then gives the position. The
    start takes the registrations' yaw, not the given one (a first registration in the filter from 0.1 rad off
    stopped in a local optimum 0.0075 rad from it on the matrix's upside_down_imu world), and the fix's position."""
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]))
    init.set_initial_pose(np.array([1.0, 2.0, 0.0]), quaternion_from_rpy(0.0, 0.0, 0.6))
    for k in range(201):  # 1 s at rest, 200 Hz
        init.add_imu(k * 0.005, UP, np.zeros(3))
    found = np.eye(4)
    found[:3, :3] = rotation_matrix(quaternion_from_rpy(0.0, 0.0, 0.5))
    found[:3, 3] = [1.2, 2.1, 0.0]
    init.add_registration(1.0, found, np.eye(6) * 1e-4)
    init.add_fix(GnssPosition(1.0, "gnss", np.array([1.25, 2.05, 0.3]), np.eye(3) * 4e-4, 2, True))
    result = init.result()
    assert result.yaw_source == "initial_pose" and result.position_source == "gnss"
    assert rpy_from_quaternion(result.orientation)[2] == pytest.approx(0.5, abs=1e-12)  # the gyro turned 0 since
    assert np.allclose(result.position, [1.25, 2.05, 0.3])  # no lever arm: the fix itself


def test_a_given_velocity_starts_the_filter_moving_unless_fixes_measure_one():
    """A global search's commit gives the pose and its hypothesis's constant velocity: the start takes that velocity
    (with initial_velocity_std: velocity_std None) instead of zero; fixes, when two arrive, measure it instead."""
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]))
    init.set_initial_pose(np.array([1.0, 2.0, 0.0]), quaternion_from_rpy(0.0, 0.0, 0.6))
    for k in range(201):  # 1 s at rest, 200 Hz
        init.add_imu(k * 0.005, UP, np.zeros(3))
    assert np.array_equal(init.result().velocity, np.zeros(3))  # nothing given: the zero guess
    init.set_initial_velocity(np.array([2.4, 1.8, 0.1]))
    result = init.result()
    assert result.velocity.tolist() == [2.4, 1.8, 0.1] and result.velocity_std is None
    for t, east in ((1.0, 0.0), (1.5, 0.5), (2.0, 1.0)):  # fixes 1 m/s east
        init.add_fix(GnssPosition(t, "gnss", np.array([east, 0.0, 0.0]), np.eye(3) * 1e-4, 2, True))
    result = init.result()
    assert result.velocity == pytest.approx([1.0, 0.0, 0.0], abs=1e-6) and result.velocity_std is not None


# -- parameters -----------------------------------------------------------------------------------------------------


def test_defaults_are_valid_and_documented():
    p = Fusion3dParams()
    P.validate(p)
    infos = P.spec(Fusion3dParams)
    assert len(infos) >= 35
    for info in infos:
        assert info.doc and info.group
        if info.kind in ("int", "float"):
            assert info.low <= info.default <= info.high and info.step > 0
            # the global search's counts and scores (prism_loc.global3d.params, shared with ndt3d) have no unit
            shared = info.name.startswith(("bbs_", "reloc3d_"))
            assert info.unit or shared or info.name in ("gate_probability", "gnss_min_status"), info.name
    assert p.gate_probability == 0.999 and p.map_to_base_fallback is True and p.gravity == STANDARD_GRAVITY


def test_the_constructor_and_the_cross_field_checks_name_the_fields():
    defaults = Fusion3dParams()  # each field alone out of range: tests/test_params.py, for every backend
    with pytest.raises(UserError, match=r"gate_probability"):
        Fusion3dParams(gate_probability=1.5)  # the constructor checks too
    # in range alone but not together, or not one of the kernel's neighbourhoods: named too
    with pytest.raises(UserError, match=r"ndt_max_range \(5.0\) must exceed ndt_min_range \(10.0\)"):
        P.replace(defaults, ndt_min_range=10.0, ndt_max_range=5.0)
    with pytest.raises(UserError, match=r"ndt_neighbours 8: expected 1, 7 or 27"):
        P.replace(defaults, ndt_neighbours=8)


def test_yaml_round_trip(tmp_path):
    params = P.replace(Fusion3dParams(), datum_latitude=48.1, gnss_min_status=2, imu_frame_id="imu_link")
    P.dump_yaml(params, tmp_path / "f.yaml", backend="fusion3d")
    assert P.load_yaml(Fusion3dParams, tmp_path / "f.yaml", backend="fusion3d") == params


def test_a_1_hz_track_started_in_motion_gives_the_chord_velocity_with_its_std():
    """Driving at 7 m/s along 60 deg from the first sample, fixes at 1 Hz with 0.3 m noise: fewer than 3 fixes fall in
    2 s, so the quadratic fit cannot run. The chord's end fixes give the velocity (it gave zero before, which left a
    moving car's filter 7 m/s off behind a small initial_velocity_std). The std is the fixes' noise over dt,
    sqrt(2 * 0.09) / 1 s = 0.42 m/s, and 2 m/s^2 held for dt / 2 = 1.0 m/s: hypot = 1.09 m/s."""
    heading = np.radians(60.0)
    q_wb = quaternion_from_rpy(0.0, 0.0, heading)
    velocity = 7.0 * np.array([np.cos(heading), np.sin(heading), 0.0])
    rng = np.random.default_rng(3)
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), StillSettings(window=1.0), yaw_track_min_distance=5.0)
    result = None
    for k in range(0, 100 * 5):  # 100 Hz IMU, constant velocity: the specific force is gravity alone
        t = k * 0.01
        init.add_imu(t, rotation_matrix(q_wb).T @ UP, np.zeros(3))
        if k % 100 == 50:  # 1 Hz fixes from 0.5 s on
            antenna = velocity * t + rng.normal(0.0, 0.3, 3)
            init.add_fix(GnssPosition(t, "gnss", antenna, np.eye(3) * 0.09, 2, True))
            result = init.result()
            if result is not None:
                break
    assert result is not None and result.yaw_source == "gnss_track"
    assert result.velocity_std == pytest.approx(np.hypot(np.sqrt(2 * 0.09), 1.0), rel=1e-12)
    # Two fixes 1 s apart: the error is their noise difference, within 3 std of 0.42 m/s per axis.
    assert np.linalg.norm(result.velocity - velocity) < 3 * np.sqrt(2 * 0.09) * np.sqrt(3)
    assert np.linalg.norm(result.velocity) > 5.0

"""fusion3d's start in motion, its datum and its self-trust: the fixes' velocity, a steady drive that is not rest,
the lock-out guard's widening, the WARN of a filter refusing most corrections, and fixes refused far from the datum.
"""

from __future__ import annotations

import warnings

import numpy as np
import pymap3d
import pytest

from prism_loc import params as P
from prism_loc.fusion3d.eskf import DAB, DP, DV, DWB, ERROR_DIM, Eskf, ImuNoise, NominalState
from prism_loc.fusion3d.fix_motion import fix_velocity, mean_velocity, moved
from prism_loc.fusion3d.gate import LockoutGuard
from prism_loc.fusion3d.gated_update import gated_update
from prism_loc.fusion3d.gnss import GnssPosition
from prism_loc.fusion3d.initialization import Initializer, StillSettings
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.measurements import point_measurement
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.refusals import RefusalWindow
from prism_loc.fusion3d.seeding import prior_variance
from prism_loc.geometry import rpy_from_quaternion
from prism_loc.messages import Imu, NavSatFix

G = 9.80665  # m/s^2
DATUM = (48.2629, 11.6681, 480.0)  # the 3D sample's


def test_fix_velocity_is_exact_for_a_constant_acceleration_and_its_covariance_is_the_fit_s():
    # 5 Hz over 2 s, p = p0 + v0 t + a t^2 / 2 without noise: the quadratic's slope at the latest fix is v(t_last)
    t = np.arange(11) * 0.2
    v0, a = np.array([1.0, -0.5, 0.1]), np.array([0.3, 0.2, 0.0])
    p = np.array([5.0, 6.0, 7.0]) + np.outer(t, v0) + 0.5 * np.outer(t**2, a)
    v, cov = fix_velocity(t, p, [4e-4] * len(t))
    assert np.allclose(v, v0 + a * t[-1], atol=1e-9)
    # sigma^2 (A^T A)^-1 of the t^2, t, 1 design at t - t_last, the slope's entry: 1.77^2 x 4e-4 for 11 fixes over 2 s
    s = t - t[-1]
    design = np.stack([s**2, s, np.ones_like(s)], axis=1)
    assert cov[0, 0] == pytest.approx(4e-4 * np.linalg.inv(design.T @ design)[1, 1], rel=1e-12)
    assert 0.034 < np.sqrt(cov[0, 0]) < 0.037  # 1.77 x 2 cm
    # two fixes (a 1 Hz receiver): their chord, with TRACK_ACCELERATION (2 m/s^2) held for half the interval
    v2, cov2 = fix_velocity([0.0, 1.0], [np.zeros(3), np.array([3.0, 4.0, 0.0])], [0.09, 0.09])
    assert np.allclose(v2, [3.0, 4.0, 0.0]) and cov2[0, 0] == pytest.approx(2 * 0.09 + 1.0**2, rel=1e-12)
    assert fix_velocity([1.0], [np.zeros(3)], [1.0]) is None


def test_moving_fixes_are_not_rest_and_resting_ones_are():
    rng = np.random.default_rng(4)
    t = np.arange(6) * 0.2  # 1 s of 5 Hz RTK fixes (2 cm): the line's velocity std 0.024 m/s
    rest = rng.normal(0.0, 0.02, (6, 3))
    creeping = rest + np.outer(t, [0.3, 0.0, 0.0])  # 0.3 m/s: ~12 sigma
    assert not moved(mean_velocity(t, rest, [4e-4] * 6))
    assert moved(mean_velocity(t, creeping, [4e-4] * 6))
    assert moved(mean_velocity(t[:4], creeping[:4], [4e-4] * 4))  # 4 fixes over 0.6 s: 0.045 m/s std
    assert not moved(None)


def _steady_turn(init: Initializer, rate: float, speed: float, duration: float) -> None:
    """A level base_link (IMU = base_link) driving forward at `speed` m/s and turning at `rate` rad/s from t = 0:
    the gyro reads the turn, the accelerometer gravity plus the centripetal w x v; 5 Hz fixes 2 cm apart from the
    truth on the arc (radius speed / rate, starting at the origin heading east)."""
    rng = np.random.default_rng(7)
    force = np.array([0.0, rate * speed, G])  # w x v = (0, 0, w) x (v, 0, 0) = (0, w v, 0)
    for k in range(int(duration * 200) + 1):
        t = k * 0.005
        init.add_imu(t, force, np.array([0.0, 0.0, rate]))
        if k % 40 == 0:
            radius, yaw = speed / rate, rate * t
            arc = np.array([radius * np.sin(yaw), radius * (1.0 - np.cos(yaw)), 0.0])
            init.add_fix(GnssPosition(t, "gnss", arc + rng.normal(0.0, 0.02, 3), np.eye(3) * 4e-4, 2, True))


def test_a_steady_turn_is_not_still_gives_no_gyro_bias_and_level_attitude_and_the_fixes_velocity():
    """The issue's start: driving and turning steadily from the first sample passes the IMU's spread test (no
    vibration). Before, the turn rate (0.33 rad/s here) became the gyro bias, the velocity started at 0 and roll was
    atan(w v / g) = 0.034 rad off; now the fixes say it moves."""
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), StillSettings(window=1.0))
    init.set_yaw(0.0, "test")
    _steady_turn(init, rate=1.0 / 3.0, speed=1.0, duration=1.2)
    start = init.result()
    assert start is not None and start.moving
    assert np.array_equal(start.gyro_bias, np.zeros(3))
    roll, pitch, _ = rpy_from_quaternion(start.orientation)
    # w x v taken out with the fixes' speed (std ~0.085 m/s): roll within 3 of its w / g x 0.085 = 0.003 rad
    # (0.034 rad without); pitch 0 but what the turn since the window (0.07 rad) made of that roll
    assert abs(roll) < 0.009 and abs(pitch) < 0.001
    # the velocity on the arc at the latest fix (1.2 s): (cos, sin) of the heading w t, within 3 of the fit's std
    heading = (1.0 / 3.0) * 1.2
    truth = np.array([np.cos(heading), np.sin(heading), 0.0])
    assert start.velocity_std is not None and start.velocity_std < 0.12
    assert np.linalg.norm(start.velocity - truth) < 3.0 * np.sqrt(3.0) * start.velocity_std


def _vibrating_drive(init: Initializer, speed: float, duration: float, fixes: bool = True) -> None:
    """A level base_link (IMU = base_link) driving east at `speed` m/s from t = 0 with a vibrating IMU: white noise
    at fusion3d's default densities (a real IMU's, 0.02 m/s^2/sqrt(Hz) and 0.002 rad/s/sqrt(Hz)) at 200 Hz, 0.28 m/s^2
    and 0.028 rad/s per sample, 5.7x and 2.8x the still test's limits; 5 Hz fixes 2 cm apart from the truth."""
    rng = np.random.default_rng(11)
    accel_std, gyro_std = 0.02 * np.sqrt(200.0), 0.002 * np.sqrt(200.0)
    for k in range(int(duration * 200) + 1):
        t = k * 0.005
        init.add_imu(t, np.array([0.0, 0.0, G]) + rng.normal(0.0, accel_std, 3), rng.normal(0.0, gyro_std, 3))
        if fixes and k % 40 == 0:
            truth = np.array([speed * t, 0.0, 0.0])
            init.add_fix(GnssPosition(t, "gnss", truth + rng.normal(0.0, 0.02, 3), np.eye(3) * 4e-4, 2, True))


def test_a_vibrating_drive_starts_from_the_fixes_motion_without_a_still_window():
    """Vibration fails the still test at every window; the fixes' motion starts the attitude anyway (roll and pitch
    from the window's mean force, no gyro bias), where before it waited until the vehicle stopped."""
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), StillSettings(window=1.0))
    init.set_yaw(0.0, "test")
    _vibrating_drive(init, speed=1.5, duration=0.8)  # not yet a full window (0.9 s)
    assert init.result() is None and "stand still for 1 s, or for GNSS fixes that show motion" in init.waiting_for()
    _vibrating_drive(init, speed=1.5, duration=1.2)
    start = init.result()
    assert start is not None and start.moving and np.array_equal(start.gyro_bias, np.zeros(3))
    # the mean of 180-200 samples of 0.28 m/s^2: 0.02 m/s^2 per axis, 0.002 rad of roll or pitch; within 4 of it
    roll, pitch, _ = rpy_from_quaternion(start.orientation)
    assert abs(roll) < 0.008 and abs(pitch) < 0.008, (roll, pitch)
    assert np.linalg.norm(start.velocity - [1.5, 0.0, 0.0]) < 3.0 * np.sqrt(3.0) * start.velocity_std


def test_a_vibrating_imu_without_fixes_waits_and_says_so_as_a_warning():
    """Without fixes (or registrations) a shaking IMU is not known to move: no start, and the status is WARN with
    what it waits for (it was OK while waiting), also as the diagnostics value `waiting_for`."""
    loc = Fusion3dLocalizer(P.replace(Fusion3dParams(), imu_frame_id="imu"))
    rng = np.random.default_rng(5)
    for t in np.arange(0.0, 3.0, 0.005):
        accel = np.array([0.0, 0.0, G]) + rng.normal(0.0, 0.28, 3)
        loc.add_imu(Imu(float(t), "imu", np.array([0, 0, 0, 1.0]), rng.normal(0.0, 0.028, 3), accel))
    state = loc.state()
    assert not state.initialized and state.level == "WARN"
    expected = "waiting for the IMU to stand still for 1 s, or for GNSS fixes that show motion (roll, pitch)"
    assert state.message == expected and state.diagnostics["waiting_for"] == expected


def test_rest_keeps_the_still_window_s_gyro_bias():
    init = Initializer(np.array([0.0, 0.0, 0.0, 1.0]), StillSettings(window=1.0))
    init.set_yaw(0.0, "test")
    bias = np.array([0.002, -0.003, 0.004])
    for k in range(241):
        init.add_imu(k * 0.005, np.array([0.0, 0.0, G]), bias)
        if k % 40 == 0:
            init.add_fix(GnssPosition(k * 0.005, "gnss", np.zeros(3), np.eye(3) * 4e-4, 2, True))
    start = init.result()
    assert not start.moving and np.allclose(start.gyro_bias, bias, atol=1e-15)
    assert np.linalg.norm(start.velocity) < 1e-9 and start.velocity_std < 0.12


def test_the_lockout_widens_velocity_and_biases_back_to_their_prior():
    p = Fusion3dParams()
    filt = Eskf(NominalState(), np.eye(ERROR_DIM) * 1e-6, ImuNoise(0.02, 0.002, 5e-4, 5e-5), G)
    guard = LockoutGuard(consecutive={"gnss": p.gate_lockout_rejections})
    m = point_measurement(filt.x, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.eye(3) * 4e-4)
    update = gated_update(filt, m, guard, "gnss", p.gate_lockout_rejections, p.gate_probability, prior_variance(p))
    assert update.forced
    prior = prior_variance(p)
    for block in (DV, DAB, DWB):  # at least the first variances (the update itself only shrinks them a little)
        assert np.all(np.diag(filt.P[block, block]) >= 0.5 * prior[block]), block
    assert filt.P[DP, DP][0, 0] < 1.0  # the position took the fix
    assert np.all(np.linalg.eigvalsh(0.5 * (filt.P + filt.P.T)) > 0.0)


def test_the_refusal_window_warns_on_a_majority_not_on_a_jump():
    window = RefusalWindow(window=5.0)
    for k in range(25):  # 5 s of 5 Hz fixes, 5 refused in a row (a 1 s jump)
        window.add("gnss", k * 0.2, refused=10 <= k < 15)
    assert window.warning(4.8) == "" and window.values(4.8)["refused_share_gnss"] == pytest.approx(0.2)
    for k in range(25, 50):  # then 18 of the next 25 refused (the 73 %)
        window.add("gnss", k * 0.2, refused=k % 4 != 1)
    message = window.warning(9.9)  # the fixes in (4.9, 9.9] s
    assert message.startswith("inconsistent: refused 18 of 25 GNSS fixes in the last 5 s (refusal_window)")
    assert window.warning(30.0) == ""  # nothing recent: an outage is correction_timeout's


def _fix(stamp: float, lat: float, lon: float, alt: float = 480.0) -> NavSatFix:
    return NavSatFix(stamp, "gnss", lat, lon, alt, 2, 1, np.eye(3) * 4e-4, 2)


def _still_imu(loc: Fusion3dLocalizer, t0: float, t1: float) -> None:
    for t in np.arange(t0, t1, 0.005):
        loc.add_imu(Imu(float(t), "imu", np.array([0, 0, 0, 1.0]), np.zeros(3), np.array([0.0, 0.0, G])))


def test_without_a_map_an_unset_datum_is_the_first_fix_as_navsat_transform_does():
    loc = Fusion3dLocalizer(P.replace(Fusion3dParams(), imu_frame_id="imu"))
    loc.set_initial_pose(0.0, np.zeros(3), np.eye(3))
    for k in range(10):  # 2 s at rest in Munich, 4,800 km from latitude 0, longitude 0
        _still_imu(loc, 0.2 * k, 0.2 * (k + 1))
        loc.add_gnss(_fix(0.2 * (k + 1), *DATUM))
    state = loc.state()
    assert state.initialized and state.level == "OK", state.message
    assert state.diagnostics["datum_source"].startswith("first fix (datum_latitude / datum_longitude not set")
    assert np.linalg.norm(state.position) < 0.05 and state.diagnostics["gnss_fused"] >= 4


def test_with_a_map_an_unset_datum_refuses_the_fixes_with_an_error_naming_the_parameters():
    ground = np.stack(np.meshgrid(np.arange(-10, 10, 0.5), np.arange(-10, 10, 0.5), [0.0]), -1).reshape(-1, 3)
    loc = Fusion3dLocalizer(P.replace(Fusion3dParams(), imu_frame_id="imu"), cloud_map=ground)
    _still_imu(loc, 0.0, 0.5)
    loc.add_gnss(_fix(0.5, *DATUM))
    state = loc.state()
    assert state.level == "ERROR" and not state.initialized
    # Munich from latitude 0, longitude 0 in a straight line through the earth (the ENU vector's length)
    assert "is 5,298.0 km from the datum (datum_latitude 0, datum_longitude 0: not set)" in state.message
    assert "set datum_latitude, datum_longitude and datum_altitude" in state.message
    assert state.diagnostics["gnss_far_from_datum"] == 1 and state.diagnostics["gnss_fused"] == 0


def test_fixes_at_latitude_90_are_refused_far_from_the_datum_never_fused_and_warn_nothing():
    params = P.replace(Fusion3dParams(), datum_latitude=DATUM[0], datum_longitude=DATUM[1], datum_altitude=DATUM[2])
    loc = Fusion3dLocalizer(P.replace(params, imu_frame_id="imu"))
    loc.set_initial_pose(0.0, np.zeros(3), np.eye(3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for k in range(30):  # 6 s: past gate_lockout_rejections (10), which fused one before
            _still_imu(loc, 0.2 * k, 0.2 * (k + 1))
            loc.add_gnss(_fix(0.2 * (k + 1), 90.0, 0.0))
    state = loc.state()
    assert state.initialized and state.level == "ERROR"
    assert "beyond gnss_max_datum_distance 10000 m: GNSS refused" in state.message
    assert "(datum_latitude 48.2629, datum_longitude 11.6681)" in state.message
    assert state.diagnostics["gnss_fused"] == 0 and state.diagnostics["gnss_lockout_resets"] == 0
    assert np.linalg.norm(state.position) < 1.0  # where the initial pose put it, not 4,600 km north
    # a good fix clears the error
    loc.add_gnss(_fix(6.2, *pymap3d.enu2geodetic(0.0, 0.0, 0.0, *DATUM)))
    assert loc.state().level != "ERROR"

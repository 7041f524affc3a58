"""fusion3d ESKF (Solà 2017): propagation against an analytic trajectory, Fx against finite differences, the update,
the injection and the reset."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.fusion3d.eskf import (
    DP,
    DTH,
    ERROR_DIM,
    STANDARD_GRAVITY,
    Eskf,
    ImuNoise,
    NominalState,
    inject,
    nominal_step,
    process_noise,
    reset_jacobian,
    transition_jacobian,
)
from prism_loc.fusion3d.measurements import point_measurement, pose_measurement
from prism_loc.fusion3d.so3 import exp_quaternion, log_quaternion, rotation_matrix
from prism_loc.geometry import quaternion_conjugate, quaternion_from_rpy, quaternion_multiply, quaternion_to_matrix

G = np.array([0.0, 0.0, -STANDARD_GRAVITY])


# -- an analytic trajectory: a turn at 0.3 rad/s with growing speed, a vertical wave, rolling and pitching ----------


def _trajectory(t: float):
    """(p, v, a, q, body rate) at t s, all analytic: p is a circle of radius 5 m plus 0.1 t^2 along x."""
    w, r = 0.3, 5.0
    p = np.array([r * np.sin(w * t) + 0.1 * t * t, r * (1 - np.cos(w * t)), 0.2 * np.sin(0.5 * t)])
    v = np.array([r * w * np.cos(w * t) + 0.2 * t, r * w * np.sin(w * t), 0.1 * np.cos(0.5 * t)])
    a = np.array([-r * w * w * np.sin(w * t) + 0.2, r * w * w * np.cos(w * t), -0.05 * np.sin(0.5 * t)])
    roll, droll = 0.1 * np.sin(0.7 * t), 0.07 * np.cos(0.7 * t)
    pitch, dpitch = 0.05 * np.sin(0.4 * t), 0.02 * np.cos(0.4 * t)
    yaw, dyaw = 0.2 + w * t, w
    q = quaternion_from_rpy(roll, pitch, yaw)
    # Body rates of ZYX Euler angles: w_b = [r' - y' sin p, p' cos r + y' sin r cos p, -p' sin r + y' cos r cos p]
    rate = np.array(
        [
            droll - dyaw * np.sin(pitch),
            dpitch * np.cos(roll) + dyaw * np.sin(roll) * np.cos(pitch),
            -dpitch * np.sin(roll) + dyaw * np.cos(roll) * np.cos(pitch),
        ]
    )
    return p, v, a, q, rate


def _imu(t: float):
    """Zero-noise IMU at t: specific force R^T (a - g), body rates."""
    _, _, a, q, rate = _trajectory(t)
    return rotation_matrix(q).T @ (a - G), rate


def _propagate_along(rate_hz: float, duration: float) -> tuple[float, float]:
    """(position error m, orientation error rad) after dead-reckoning the analytic IMU from the true start."""
    p0, v0, _, q0, _ = _trajectory(0.0)
    filt = Eskf(NominalState(p=p0, v=v0, q=q0), np.zeros((15, 15)), ImuNoise())
    dt = 1.0 / rate_hz
    steps = round(duration * rate_hz)
    prev = _imu(0.0)
    for k in range(1, steps + 1):
        cur = _imu(k * dt)
        # The mean of the interval's two samples, as the localizer feeds them (trapezoid in the measurements).
        filt.propagate(0.5 * (prev[0] + cur[0]), 0.5 * (prev[1] + cur[1]), dt)
        prev = cur
    p, _, _, q, _ = _trajectory(steps * dt)
    rot_err = np.linalg.norm(log_quaternion(quaternion_multiply(quaternion_conjugate(q), filt.x.q)))
    return float(np.linalg.norm(filt.x.p - p)), float(rot_err)


def test_zero_noise_propagation_follows_the_analytic_turn_and_is_second_order():
    pos_err, rot_err = _propagate_along(200.0, 10.0)
    # The trajectory moves ~40 m in 10 s; a second-order scheme at dt = 5 ms leaves errors of order
    # T^2 / 2 * dt^2 * (second derivative of the world acceleration, <~ 0.1 m/s^4) ~ 50 * 2.5e-5 * 0.1 ~ 1e-4 m:
    # bound 1 mm (measured: 2.5e-5 m, 1e-7 rad).
    assert pos_err < 1e-3
    assert rot_err < 1e-5
    # Second order: halving dt divides the error by ~4 (a first-order Euler scheme would give ~2).
    pos_err_fine, rot_err_fine = _propagate_along(400.0, 10.0)
    assert 3.0 < pos_err / pos_err_fine < 5.0
    assert rot_err_fine < rot_err


# -- Fx against finite differences of the nominal + error composition ------------------------------------------------


def _minus(a: NominalState, b: NominalState) -> np.ndarray:
    """a (-) b (15,): vector differences and the local Log(q_b^-1 q_a) (Solà eq. 105)."""
    return np.concatenate(
        [
            a.p - b.p,
            a.v - b.v,
            log_quaternion(quaternion_multiply(quaternion_conjugate(b.q), a.q)),
            a.accel_bias - b.accel_bias,
            a.gyro_bias - b.gyro_bias,
        ]
    )


@pytest.mark.parametrize("dt", [0.005, 0.1])
def test_transition_jacobian_matches_finite_differences_of_the_error_state(dt):
    rng = np.random.default_rng(3)
    state = NominalState(
        p=rng.normal(size=3),
        v=rng.normal(size=3),
        q=quaternion_from_rpy(0.3, -0.4, 2.0),
        accel_bias=0.1 * rng.normal(size=3),
        gyro_bias=0.05 * rng.normal(size=3),
    )
    accel, gyro = np.array([1.0, -2.0, 9.5]), np.array([0.4, -0.7, 1.5])
    base = nominal_step(state, accel, gyro, dt, G)
    eps = 1e-6
    numeric = np.zeros((ERROR_DIM, ERROR_DIM))
    for i in range(ERROR_DIM):
        d = np.zeros(ERROR_DIM)
        d[i] = eps
        plus = _minus(nominal_step(inject(state, d), accel, gyro, dt, G), base)
        minus = _minus(nominal_step(inject(state, -d), accel, gyro, dt, G), base)
        numeric[:, i] = (plus - minus) / (2 * eps)
    analytic = transition_jacobian(state, accel, gyro, dt)
    assert np.max(np.abs(analytic - numeric)) < 1e-7
    # Not vacuous: the first-order Solà eq. 269 block of dv / dtheta (-R [a]x dt) differs at dt = 0.1 s.
    if dt == 0.1:
        a = accel - state.accel_bias
        r = rotation_matrix(state.q)
        skew_a = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        assert np.max(np.abs(numeric[3:6, 6:9] - (-r @ skew_a * dt))) > 1e-3


def test_process_noise_is_the_densities_integrated_over_dt():
    noise = ImuNoise(0.02, 0.002, 0.0005, 0.00005)
    q = process_noise(noise, 0.005)
    # Solà eq. 271 with sigma = density / sqrt(dt): sigma^2 dt^2 = density^2 dt.
    assert q[3, 3] == pytest.approx(0.02**2 * 0.005)
    assert q[6, 6] == pytest.approx(0.002**2 * 0.005)
    assert q[9, 9] == pytest.approx(0.0005**2 * 0.005)
    assert q[12, 12] == pytest.approx(0.00005**2 * 0.005)
    assert np.all(q[0:3] == 0.0)  # no impulse on the position (Fi's first block row is zero)


def test_covariance_of_a_still_imu_grows_as_the_random_walk_says():
    # At rest with only gyro white noise, the attitude variance after T s is n_w^2 T (a random walk of the angle).
    noise = ImuNoise(gyro_noise_density=0.01)
    filt = Eskf(NominalState(), np.zeros((15, 15)), noise)
    for _ in range(1000):
        filt.propagate(np.array([0.0, 0.0, STANDARD_GRAVITY]), np.zeros(3), 0.01)
    assert filt.P[8, 8] == pytest.approx(0.01**2 * 10.0, rel=1e-9)
    assert np.allclose(filt.x.p, 0.0, atol=1e-12) and np.allclose(filt.x.v, 0.0, atol=1e-12)


@pytest.mark.parametrize("rate, duration", [(0.5, 2.0), (0.25, 4.0), (-1.0, 1.0)])
def test_turn_noise_grows_with_the_angle_turned_not_the_time(rate, duration):
    # Only the turn terms: a level turn of 1 rad about z at any rate leaves yaw variance s_w^2 * 1 rad and velocity
    # variance s_a^2 * 1 rad per axis (process_noise: s^2 |w| dt summed over the turn = s^2 A). Roll and pitch get
    # none (no rate about x, y), and the yaw error does not leak into the velocity: the specific force [0, 0, g] is
    # parallel to the turn's axis ([a]x e_z = 0 in Fx's dv / dtheta block).
    noise = ImuNoise(gyro_turn_std=0.04, accel_turn_std=0.4)
    filt = Eskf(NominalState(), np.zeros((15, 15)), noise)
    steps = round(duration / 0.01)
    for _ in range(steps):
        filt.propagate(np.array([0.0, 0.0, STANDARD_GRAVITY]), np.array([0.0, 0.0, rate]), 0.01)
    assert abs(rate) * duration == pytest.approx(1.0)
    assert filt.P[8, 8] == pytest.approx(0.04**2 * 1.0, rel=1e-9)
    assert filt.P[6, 6] == 0.0 and filt.P[7, 7] == 0.0
    assert np.diag(filt.P)[3:6] == pytest.approx([0.4**2 * 1.0] * 3, rel=1e-9)
    # Without a turn the same noise adds nothing: a still IMU keeps a zero covariance.
    still = Eskf(NominalState(), np.zeros((15, 15)), noise)
    for _ in range(100):
        still.propagate(np.array([0.0, 0.0, STANDARD_GRAVITY]), np.zeros(3), 0.01)
    assert np.all(still.P == 0.0)


# -- update, injection, reset ---------------------------------------------------------------------------------------


def _spread_covariance() -> np.ndarray:
    return np.diag([1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4])


def test_a_perfect_position_fix_moves_the_state_toward_the_truth_and_shrinks_p():
    truth = np.array([10.0, -4.0, 1.0])
    lever = np.array([0.5, 0.0, 1.2])  # GNSS antenna 0.5 m ahead, 1.2 m up
    q = quaternion_from_rpy(0.0, 0.0, 0.8)
    filt = Eskf(NominalState(p=truth + np.array([0.6, -0.4, 0.3]), q=q), _spread_covariance(), ImuNoise())
    antenna = truth + rotation_matrix(q) @ lever
    before = filt.P.copy()
    m = point_measurement(filt.x, lever, antenna, np.eye(3) * 0.01**2)
    assert np.allclose(m.residual, truth - filt.x.p)  # same orientation: the residual is the position offset
    outcome = filt.update(m.residual, m.jacobian, m.noise)
    assert outcome.accepted
    # Prior std 1 m, measurement 1 cm: the antenna's predicted position now agrees with the fix within the
    # measurement's std (K ~ 1 - 1e-4 in the measured directions, plus the second-order term of the attitude
    # correction, |dtheta|^2 / 2 * |l| with |dtheta| < 0.1 rad: < 7 mm).
    after = point_measurement(filt.x, lever, antenna, np.eye(3)).residual
    assert np.linalg.norm(after) < 0.01
    # Part of the residual is explained by the attitude (std 0.22 rad times the 1.3 m lever arm ~ 0.3 m of antenna
    # motion), so the base moves most but not all of the way: its error falls from 0.78 m by more than 10x.
    assert np.linalg.norm(filt.x.p - truth) < 0.1 * np.linalg.norm(m.residual)
    assert np.all(np.diag(filt.P)[DP] < 0.1 * np.diag(before)[DP])
    assert np.trace(filt.P) < np.trace(before)
    # (Not before - P >= 0: the reset G P G^T turns the attitude block by dtheta / 2, Solà eq. 287.)
    assert np.array_equal(filt.P, filt.P.T) and np.linalg.eigvalsh(filt.P).min() > -1e-15


def test_the_lever_arm_jacobian_matches_finite_differences():
    state = NominalState(p=np.array([1.0, 2.0, 3.0]), q=quaternion_from_rpy(0.2, -0.1, 1.3))
    lever = np.array([0.4, -0.3, 1.1])
    h = point_measurement(state, lever, np.zeros(3), np.eye(3)).jacobian
    eps = 1e-6
    for i in range(9):
        d = np.zeros(15)
        d[i] = eps
        plus = inject(state, d)
        minus = inject(state, -d)
        predicted = (plus.p + rotation_matrix(plus.q) @ lever) - (minus.p + rotation_matrix(minus.q) @ lever)
        assert np.allclose(predicted / (2 * eps), h[:, i], atol=1e-8)


def test_pose_update_corrects_orientation_and_the_reset_keeps_p_symmetric_psd():
    truth_q = quaternion_from_rpy(0.05, -0.02, 1.0)
    start_q = quaternion_multiply(truth_q, exp_quaternion(np.array([0.05, -0.08, 0.2])))
    filt = Eskf(NominalState(p=np.array([1.0, 1.0, 0.0]), q=start_q), _spread_covariance(), ImuNoise())
    offset_t, offset_q = np.array([-0.3, 0.1, -0.5]), quaternion_from_rpy(0.0, 0.1, 0.3)  # base_link in the IMU
    measured_q = quaternion_multiply(truth_q, offset_q)
    measured_p = np.array([2.0, 0.5, 0.1]) + rotation_matrix(truth_q) @ offset_t
    cov = np.diag([1e-4] * 3 + [1e-6] * 3)
    for _ in range(3):  # iterated: each step removes the error to first order
        m = pose_measurement(filt.x, measured_p, measured_q, cov, offset_t, offset_q)
        before = filt.P.copy()
        dx = filt.update(m.residual, m.jacobian, m.noise).correction
        assert np.array_equal(filt.P, filt.P.T)
        assert np.linalg.eigvalsh(filt.P).min() > -1e-15
        # The reset is G P G^T with G of the injected dtheta (Solà eq. 287): it differs from I for a big correction.
        assert reset_jacobian(dx[DTH]).shape == (15, 15) and np.trace(filt.P) < np.trace(before)
    rot_err = np.linalg.norm(log_quaternion(quaternion_multiply(quaternion_conjugate(truth_q), filt.x.q)))
    assert rot_err < 1e-4  # from 0.22 rad
    assert np.linalg.norm(filt.x.p - np.array([2.0, 0.5, 0.1])) < 0.01  # the position std of the measurement


def test_reset_jacobian_rotates_the_attitude_covariance_as_eq_287():
    dtheta = np.array([0.0, 0.0, 0.2])
    g = reset_jacobian(dtheta)
    assert np.allclose(g[6:9, 6:9], np.eye(3) - 0.5 * np.array([[0, -0.2, 0], [0.2, 0, 0], [0, 0, 0]]))
    assert np.array_equal(g[:6, :6], np.eye(6)) and np.array_equal(g[9:, 9:], np.eye(6))


def test_rotation_matrix_is_geometry_s_to_the_bit():
    # so3.rotation_matrix repeats quaternion_to_matrix on Python floats: the same bits, not merely close ones (the
    # ESKF's outputs stay byte-identical). Unit, near-unit and unnormalised quaternions, one with a zero component.
    rng = np.random.default_rng(5)
    quaternions = [*rng.normal(size=(500, 4)), *(0.3 * rng.normal(size=(100, 4))), np.array([0.0, 0.0, -0.6, 0.8])]
    for q in quaternions:
        assert np.array_equal(rotation_matrix(q), quaternion_to_matrix(q)), q
    assert rotation_matrix(np.array([0.0, 0.0, 0.0, 2.0])).tolist() == np.eye(3).tolist()


def test_base_in_imu_is_the_mounts_inverse_kept_for_the_same_mount() -> None:
    # frames.base_in_imu keeps the last mount's inverse (asked ~4 times a scan): the same read-only arrays for the
    # same mount object, recomputed for another (a snapshot's copy), and always the inverse: mount (+) inverse = 0.
    import copy

    from prism_loc.fusion3d.frames import base_in_imu
    from prism_loc.geometry import quaternion_multiply, quaternion_rotate

    q = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
    mount = (np.array([0.4, -0.1, 0.25]), q)
    t_ib, q_ib = base_in_imu(mount)
    np.testing.assert_allclose(mount[0] + quaternion_rotate(q, t_ib), 0.0, atol=1e-15)
    np.testing.assert_allclose(quaternion_multiply(q, q_ib), [0.0, 0.0, 0.0, 1.0], atol=1e-15)
    assert base_in_imu(mount)[0] is t_ib and not t_ib.flags.writeable and not q_ib.flags.writeable
    copied = copy.deepcopy(mount)
    again = base_in_imu(copied)
    assert again[0] is not t_ib and np.array_equal(again[0], t_ib) and np.array_equal(again[1], q_ib)
    moved = (np.array([1.0, 2.0, 3.0]), q)
    np.testing.assert_allclose(base_in_imu(moved)[0], -quaternion_rotate(q_ib, moved[0]), atol=1e-15)


def test_base_twist_only_is_base_twists_twist_to_the_bit() -> None:
    # correct_with_cloud takes base_twist_only (no covariance) when it does not deskew, base_twist when it does: the
    # same twist. A robot at 2 m/s turning at 0.5 rad/s, the IMU 0.3 m ahead of base_link: v_base = R_bi (R^T v +
    # w x t_ib) has the lever arm's w x t_ib = 0.5 * 0.3 m/s sideways (base_link is behind the turning IMU).
    from prism_loc.fusion3d.output import base_twist, base_twist_only

    q = quaternion_from_rpy(0.0, 0.0, 0.7)
    filt = Eskf(NominalState(p=np.zeros(3), v=quaternion_to_matrix(q) @ [2.0, 0.0, 0.0], q=q), np.eye(15) * 0.01,
                ImuNoise())  # fmt: skip
    mount = (np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    twist, cov = base_twist(filt, np.array([0.0, 0.0, 0.5]), mount, 1e-4)
    assert np.array_equal(base_twist_only(filt, np.array([0.0, 0.0, 0.5]), mount), twist) and cov.shape == (6, 6)
    np.testing.assert_allclose(twist, [2.0, -0.15, 0.0, 0.0, 0.0, 0.5], atol=1e-12)

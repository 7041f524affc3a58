"""The IMU, the GNSS receiver and the wheel odometry of the 3D drive, from the true motion.

IMU (sensor_msgs/Imu in the imu frame, REP-145): angular velocity and specific force f = R^T (a - g) of the
imu frame itself (its lever arm included, by differentiating the imu frame's own trajectory), plus a
constant bias drawn once per world and white noise per sample. At rest on flat ground it reads
+9.80665 m/s^2 along the imu frame's axis that points up. Derivatives are central differences over
`DIFF_STEP` of the exact trajectory (positions ~ 30 m: rounding ~ 1e-15 * 30 / 1e-6 = 3e-8 m/s^2).

A realistic IMU (`ImuModel.averaged`, the vibration densities; all off by default, so the bundled sample keeps its
bytes): a real IMU reports the mean over its sample period, not the value at an instant, so
- `averaged`: the acceleration is the velocity change over the period centred on the stamp, divided by the period,
  and the rate the rotation over it (the rotation vector of R(t - T/2)^T R(t + T/2), over T). The ideal one's 1 ms
  second difference turns the lever arm's velocity step where a corner begins (its yaw rate steps: w x l jumps) into
  one ~100 m/s^2 sample, 0.5 m/s once integrated over 5 ms; averaged, the same step is one sample whose integral is
  the step. Centred, so that the filter's trapezoid over [t_k-1, t_k] (fusion3d localizer.add_imu) is centred on its
  interval: no half-sample lag.
- vibration: white noise of density `accel_vibration_density` (m/s^2/sqrt(Hz)) and `gyro_vibration_density`
  (rad/s/sqrt(Hz)) at or above `vibration_full_speed` m/s, scaled linearly with the imu frame's speed below it (a
  vehicle at rest does not shake); per sample std = density sqrt(rate) (Kalibr's discrete-time noise), added in
  quadrature to the base per-sample noise. At the densities fusion3d assumes by default (0.02, 0.002: a real IMU's),
  200 Hz samples spread 0.28 m/s^2 and 0.028 rad/s, beyond the still test's 0.05 and 0.01.

GNSS (sensor_msgs/NavSatFix): the antenna's true position in map (= ENU at the datum) converted to WGS84
with pymap3d.enu2geodetic, with white noise; status 2 (GBAS: RTK fixed) and a diagonal covariance.

Wheel odometry: prism_loc.sim.odometry's drifting model, fed the distance the wheels roll, which on the
ramp is the 3D distance along the ground, and the yaw; it reports a planar pose (z = 0): the wheels do not
know the slope.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from prism_loc.sim.odometry import DriftingOdometry, simulate_odometry

GRAVITY = 9.80665  # m/s^2, standard gravity (the map's -z)
DIFF_STEP = 1e-3  # s


@dataclass(frozen=True)
class ImuModel:
    rate_hz: float = 200.0
    gyro_noise_std: float = 0.002  # rad/s per sample (white)
    accel_noise_std: float = 0.02  # m/s^2 per sample (white)
    gyro_bias_std: float = 0.003  # rad/s, per-axis spread of the constant bias drawn per world
    accel_bias_std: float = 0.05  # m/s^2
    # Given biases (3,) replace the drawn ones; the draw still happens, so the noise that follows is the same.
    gyro_bias: tuple[float, float, float] | None = None  # rad/s
    accel_bias: tuple[float, float, float] | None = None  # m/s^2
    averaged: bool = False  # True: rate and acceleration averaged over the sample period (see the module docstring)
    accel_vibration_density: float = 0.0  # m/s^2/sqrt(Hz) at vibration_full_speed and above
    gyro_vibration_density: float = 0.0  # rad/s/sqrt(Hz)
    vibration_full_speed: float = 1.0  # m/s: the densities ramp in linearly from 0 at rest to their full value here

    @property
    def vibrates(self) -> bool:
        return self.accel_vibration_density > 0.0 or self.gyro_vibration_density > 0.0

    def vibration_std(self, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gyro (K,) rad/s, accel (K,) m/s^2) std per sample of the vibration alone at the imu frame's speeds (K,)
        m/s: density sqrt(rate), scaled by the speed's share of vibration_full_speed."""
        share = np.clip(np.asarray(speed, dtype=float) / self.vibration_full_speed, 0.0, 1.0) * np.sqrt(self.rate_hz)
        return share * self.gyro_vibration_density, share * self.accel_vibration_density

    def per_sample_std(self, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gyro (K,) rad/s, accel (K,) m/s^2) white noise std per sample, base and vibration, at speeds (K,) m/s."""
        gyro, accel = self.vibration_std(speed)
        return np.hypot(self.gyro_noise_std, gyro), np.hypot(self.accel_noise_std, accel)


@dataclass(frozen=True)
class GnssModel:
    rate_hz: float = 5.0
    horizontal_noise_std: float = 0.02  # m, RTK fixed
    vertical_noise_std: float = 0.03  # m


Pose = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # t (K,) -> (position (K, 3), rotation (K, 3, 3))


def frame_pose(body_pose: Pose, translation: np.ndarray, rotation: np.ndarray) -> Pose:
    """The pose of a frame mounted on the body at (translation (3,), rotation (3, 3)) in base_link."""

    def pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, r = body_pose(t)
        return p + r @ translation, r @ rotation

    return pose


def frame_velocity(pose: Pose, t: np.ndarray) -> np.ndarray:
    """(K, 3) m/s of the frame `pose`'s origin at t, in the world: a central difference over DIFF_STEP."""
    return (pose(t + DIFF_STEP)[0] - pose(t - DIFF_STEP)[0]) / (2.0 * DIFF_STEP)


def averaged_imu(pose: Pose, t: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """(angular velocity (K, 3) rad/s, specific force (K, 3) m/s^2) of the frame `pose`, each the mean over the
    `period` s centred on t, in the frame at t (see the module docstring)."""
    half = 0.5 * period
    acceleration = (frame_velocity(pose, t + half) - frame_velocity(pose, t - half)) / period
    _, r_before = pose(t - half)
    _, r_zero = pose(t)
    _, r_after = pose(t + half)
    turn = Rotation.from_matrix(np.einsum("kji,kjl->kil", r_before, r_after)).as_rotvec() / period
    omega = np.einsum("kij,kj->ki", np.einsum("kji,kjl->kil", r_zero, r_before), turn)  # frame t-T/2 -> frame t
    force = np.einsum("kji,kj->ki", r_zero, acceleration + np.array([0.0, 0.0, GRAVITY]))
    return omega, force


def true_imu(pose: Pose, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angular velocity (K, 3) rad/s, specific force (K, 3) m/s^2) of the frame `pose` at t, in that frame."""
    p_minus, r_minus = pose(t - DIFF_STEP)
    p_zero, r_zero = pose(t)
    p_plus, r_plus = pose(t + DIFF_STEP)
    acceleration = (p_plus - 2.0 * p_zero + p_minus) / DIFF_STEP**2
    # Body rates: the rotation from t - h to t + h, as a rotation vector in the body frame, over 2 h.
    delta = np.einsum("kji,kjl->kil", r_minus, r_plus)
    omega = Rotation.from_matrix(delta).as_rotvec() / (2.0 * DIFF_STEP)
    # Expressed at t rather than t - h: rotate by the half step (second order, 1e-7 rad/s at 0.3 rad/s).
    half = np.einsum("kji,kjl->kil", r_zero, r_minus)
    omega = np.einsum("kij,kj->ki", half, omega)
    force = np.einsum("kji,kj->ki", r_zero, acceleration + np.array([0.0, 0.0, GRAVITY]))
    return omega, force


@dataclass
class ImuSamples:
    t: np.ndarray  # (K,) s from the start
    angular_velocity: np.ndarray  # (K, 3) rad/s, measured
    linear_acceleration: np.ndarray  # (K, 3) m/s^2, measured
    gyro_bias: np.ndarray  # (3,) rad/s
    accel_bias: np.ndarray  # (3,) m/s^2


def simulate_imu(pose: Pose, t: np.ndarray, model: ImuModel, rng: np.random.Generator) -> ImuSamples:
    gyro_bias = model.gyro_bias_std * rng.standard_normal(3)
    accel_bias = model.accel_bias_std * rng.standard_normal(3)
    if model.gyro_bias is not None:
        gyro_bias = np.array(model.gyro_bias, dtype=float)
    if model.accel_bias is not None:
        accel_bias = np.array(model.accel_bias, dtype=float)
    omega, force = averaged_imu(pose, t, 1.0 / model.rate_hz) if model.averaged else true_imu(pose, t)
    omega = omega + gyro_bias + model.gyro_noise_std * rng.standard_normal(omega.shape)
    force = force + accel_bias + model.accel_noise_std * rng.standard_normal(force.shape)
    if model.vibrates:  # drawn after the base noise, so that without vibration the samples are what they were
        gyro_std, accel_std = model.vibration_std(np.linalg.norm(frame_velocity(pose, t), axis=1))
        omega = omega + gyro_std[:, None] * rng.standard_normal(omega.shape)
        force = force + accel_std[:, None] * rng.standard_normal(force.shape)
    return ImuSamples(t, omega, force, gyro_bias, accel_bias)


@dataclass
class GnssFixes:
    t: np.ndarray  # (K,) s from the start
    true_enu: np.ndarray  # (K, 3) m, the antenna in map
    measured_enu: np.ndarray  # (K, 3) m, with noise and the jump
    geodetic: np.ndarray  # (K, 3) latitude, longitude (deg), altitude (m) of measured_enu


def simulate_gnss(
    antenna_pose: Pose,
    t: np.ndarray,
    model: GnssModel,
    datum: tuple[float, float, float],
    rng: np.random.Generator,
    outage: tuple[float, float] | None = None,
    jump: tuple[float, float, float] | None = None,
) -> GnssFixes:
    """`outage` (start, length) s: no fixes then. `jump` (start, east, north) m: that offset for 1 s from start."""
    import pymap3d  # lazy: only the 3D simulator converts to WGS84

    true_enu, _ = antenna_pose(t)
    noise = rng.standard_normal(true_enu.shape) * np.array(
        [model.horizontal_noise_std, model.horizontal_noise_std, model.vertical_noise_std]
    )
    measured = true_enu + noise
    if jump is not None:
        during = (t >= jump[0]) & (t < jump[0] + 1.0)
        measured[during, :2] += np.array(jump[1:])
    keep = np.ones(len(t), dtype=bool)
    if outage is not None:
        keep = ~((t >= outage[0]) & (t < outage[0] + outage[1]))
    lat, lon, alt = pymap3d.enu2geodetic(*measured[keep].T, *datum)
    return GnssFixes(t[keep], true_enu[keep], measured[keep], np.stack([lat, lon, alt], axis=-1))


def wheel_odometry(
    planar: np.ndarray, positions: np.ndarray, step: float, rng: np.random.Generator, yaw_drift: float = 0.0
) -> DriftingOdometry:
    """Drifting odometry from the true planar poses (N, 3) and 3D positions (N, 3) every `step` s.

    The wheels roll the 3D distance: each planar step is lengthened to it before the drift model integrates,
    so on the 13 deg ramp the odometry overestimates the planar distance by up to 1 / cos(13 deg) - 1 = 2.6 %.
    `yaw_drift` (rad/s) is a turn the odometry reports at every instant, moving or not (a yaw-rate bias, as a
    gyro-aided odometry's): the path it integrates turns by yaw_drift * t more than the truth, each step
    driven in that turned heading.
    """
    planar_step = np.diff(planar[:, :2], axis=0)
    flat = np.linalg.norm(planar_step, axis=1)
    rolled = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    scale = np.divide(rolled, flat, out=np.ones_like(flat), where=flat > 0.0)
    steps = planar_step * scale[:, None]
    unrolled = planar.copy()
    if yaw_drift:
        turn = yaw_drift * step * np.arange(len(planar))  # rad, the reported heading's excess at each sample
        c, s = np.cos(turn[:-1]), np.sin(turn[:-1])
        steps = np.stack([c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]], axis=-1)
        unrolled[:, 2] = planar[:, 2] + turn
    unrolled[1:, :2] = planar[0, :2] + np.cumsum(steps, axis=0)
    return simulate_odometry(unrolled, step, rng)

"""The filter's first state from the sensors: attitude and gyro bias from a still IMU, position from GNSS, yaw from
the best source available.

- Still detection: the last `still_window` s of IMU samples are still when every axis' standard deviation is below
  `still_accel_std_max` (m/s^2) and `still_gyro_std_max` (rad/s), and the fixes of those seconds did not move
  (fix_motion.moved) nor did NDT's registrations of the clouds of those seconds (`add_registration`, for a start
  without GNSS: from a given pose, each cloud registered from the last one's result): a steady drive spreads the
  IMU's samples as little as rest does.
- Start in motion: a window whose fixes (or registrations) moved starts the attitude whatever the IMU's spread: a
  vehicle that drives shakes its IMU (0.28 m/s^2 per 200 Hz sample at fusion3d's default, a real IMU's, 0.02
  m/s^2/sqrt(Hz), beyond still_accel_std_max), so waiting for stillness would wait until it stops. Roll and pitch come
  from the window's mean specific force less the centripetal term of the fixes' motion
  (fix_motion.gravity_in_motion: the mean of 200 samples of 0.28 m/s^2 is 0.02 m/s^2, 2 mrad), and no gyro bias
  is taken: its mean rate is the turn, not a bias (the bias starts at 0 with initial_gyro_bias_std).
- Roll and pitch from gravity: at rest the accelerometer reads the specific force f = R^T (a - g) = R^T [0, 0, g]
  (body frame), the world's up seen from the body. Rotated into base_link by the IMU mount (exact at rest: no
  lever-arm terms without motion), f_base = g [-sin(pitch), sin(roll) cos(pitch), cos(roll) cos(pitch)] for
  R = Rz(yaw) Ry(pitch) Rx(roll), so roll = atan2(f_y, f_z), pitch = atan2(-f_x, hypot(f_y, f_z)).
- Gyro bias: the mean body rate over a still window (the earth's rate, 7.3e-5 rad/s, is left in it).
- Velocity: the fixes' least-squares velocity (fix_motion.fix_velocity) with its covariance, whatever the yaw source
  (the antenna's; its lever-arm term w x R l is 0.02 m/s at 0.085 rad/s and 0.2 m, within the fit's noise); without
  two fixes the registrations' (base_link's, the same fit); without either a given one (`set_initial_velocity`),
  else zero, with initial_velocity_std.
- Yaw, in order: a given initial pose (`set_initial_pose`), refined by the registrations from it
  (`add_registration`, fixes or not; the latest one's yaw carried to now by the gyro); else a yaw the caller supplies (`set_yaw`, e.g. an NDT
  yaw sweep); else the GNSS track once the antenna has moved `yaw_track_min_distance` m: the chord's heading, which
  is base_link's heading for a forward drive (x forward) without side slip. The chord is restarted when the gyro says
  the body turned more than `yaw_track_max_turn` rad along it; for a constant-rate arc the chord's heading is the
  heading at mid-chord, so half of the gyro's turn along the chord is added to give the heading now.
- After the still window, the gyro (bias removed) carries the attitude forward, so roll and pitch stay those of now.
Position: base_link = antenna - R l (lever arm l in base_link) at the latest valid fix; without a fix, the latest
registration from the given pose (its yaw carried by the gyro, its position by the registrations' velocity: a drive
started in motion has left the given pose behind), else the given pose's (planar, z = 0). `sweep_origin` gives where
an NDT yaw sweep should start.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from prism_loc.fusion3d.fix_motion import (
    VELOCITY_WINDOW,
    fix_velocity,
    gravity_in_motion,
    mean_velocity,
    moved,
)
from prism_loc.fusion3d.gnss import GnssPosition
from prism_loc.fusion3d.so3 import exp_quaternion
from prism_loc.geometry import (
    quaternion_conjugate,
    quaternion_from_rpy,
    quaternion_multiply,
    quaternion_rotate,
    quaternion_to_matrix,
    rpy_from_quaternion,
    wrap_angle,
)


@dataclass(frozen=True)
class StillSettings:
    window: float = 1.0  # s
    accel_std_max: float = 0.05  # m/s^2, per axis
    gyro_std_max: float = 0.01  # rad/s, per axis
    min_samples: int = 20


@dataclass(frozen=True)
class InitialState:
    stamp: float  # s, the IMU sample the state holds at
    position: np.ndarray  # (3,) m, base_link in the world (ENU)
    orientation: np.ndarray  # (4,) x y z w, world <- base_link
    velocity: np.ndarray  # (3,) m/s, world (from the fixes, fix_motion.fix_velocity; zero without two fixes)
    gyro_bias: np.ndarray  # (3,) rad/s, IMU frame
    yaw_source: str  # "initial_pose", "caller: <name>" or "gnss_track"
    position_source: str  # "initial_pose", "ndt_registration" (registrations from the given pose) or "gnss"
    yaw_std: float | None = None  # rad, from the track's chord and its fixes' noise; None: the source gives none
    position_covariance: np.ndarray | None = None  # (3, 3) m^2 of the fix the position came from; None: given pose
    velocity_std: float | None = None  # m/s of `velocity` from the fixes; None: no fixes (zero is a guess)
    moving: bool = False  # the fixes moved over the attitude's window: no gyro bias was taken from it


def still_statistics(
    accel: np.ndarray, gyro: np.ndarray, settings: StillSettings
) -> tuple[bool, np.ndarray, np.ndarray]:
    """(still, mean accel (3,), mean gyro (3,)) of a window of samples (K, 3) by the variance thresholds."""
    still = bool(
        len(accel) >= settings.min_samples
        and np.all(accel.std(axis=0) <= settings.accel_std_max)
        and np.all(gyro.std(axis=0) <= settings.gyro_std_max)
    )
    return still, accel.mean(axis=0), gyro.mean(axis=0)


def roll_pitch_from_gravity(specific_force: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) rad of a frame at rest from its mean specific force (3,) (see the module docstring)."""
    fx, fy, fz = np.asarray(specific_force, dtype=float)
    return float(np.arctan2(fy, fz)), float(np.arctan2(-fx, np.hypot(fy, fz)))


class Initializer:
    """Collects IMU samples, fixes and optional yaw sources until `result()` gives the first state."""

    def __init__(
        self,
        mount_rotation: np.ndarray,
        still: StillSettings = StillSettings(),
        antenna_lever_arm: np.ndarray | None = None,
        yaw_track_min_distance: float = 5.0,
        yaw_track_max_turn: float = 0.1,
    ) -> None:
        self.q_bi = np.asarray(mount_rotation, dtype=float)  # base_link <- imu
        self.still = still
        self.lever_arm = np.zeros(3) if antenna_lever_arm is None else np.asarray(antenna_lever_arm, dtype=float)
        self.yaw_track_min_distance = float(yaw_track_min_distance)
        self.yaw_track_max_turn = float(yaw_track_max_turn)
        self._window: deque = deque()  # (stamp, accel (3,), gyro (3,))
        self.gyro_bias: np.ndarray | None = None
        self._q_base: np.ndarray | None = None  # world' <- base with an arbitrary yaw, carried by the gyro
        self._imu_stamp: float | None = None
        self._given: tuple[np.ndarray, float] | None = None  # (position, yaw)
        self._given_velocity: np.ndarray | None = None  # (3,) m/s, world (set_initial_velocity)
        self._caller_yaw: tuple[float, str] | None = None
        self._fixes: list[tuple[float, np.ndarray, float]] = []  # (stamp, antenna ENU, gyro yaw then) along a chord
        self._fix_covariances: list[np.ndarray] = []  # (3, 3) m^2 of each fix of the chord
        self._track_yaw: float | None = None
        self._track_gyro_yaw = 0.0  # the gyro-carried yaw when _track_yaw was taken
        self._track_yaw_std = 0.0  # rad
        self._recent: deque = deque()  # (stamp, antenna ENU (3,), horizontal variance m^2) of every recent fix
        self._registered: deque = deque()  # (stamp, base_link (3,), horizontal variance m^2) of recent registrations
        self._last_registration: np.ndarray | None = None  # (4, 4) map <- base_link of the latest one
        self._last_registration_at: tuple[float, float | None] = (0.0, None)  # its (stamp, gyro-carried yaw then)
        self.moving = False  # the attitude's window was steady motion, not rest

    # -- inputs ---------------------------------------------------------------------------------------------

    def add_imu(self, stamp: float, accel: np.ndarray, gyro: np.ndarray) -> None:
        accel, gyro = np.asarray(accel, dtype=float), np.asarray(gyro, dtype=float)
        if self._q_base is not None and self._imu_stamp is not None and stamp > self._imu_stamp:
            w_base = quaternion_rotate(self.q_bi, gyro - self.gyro_bias)  # body rate in base_link
            q = quaternion_multiply(self._q_base, exp_quaternion(w_base * (stamp - self._imu_stamp)))
            self._q_base = q / np.linalg.norm(q)
        self._imu_stamp = float(stamp)
        if self._q_base is not None:
            return
        self._window.append((float(stamp), accel, gyro))
        while self._window and self._window[0][0] < stamp - self.still.window:
            self._window.popleft()
        if self._window[-1][0] - self._window[0][0] < 0.9 * self.still.window:
            return
        acc = np.array([s[1] for s in self._window])
        gyr = np.array([s[2] for s in self._window])
        steady, mean_accel, mean_gyro = still_statistics(acc, gyr, self.still)
        velocity = None
        for track in (self._recent, self._registered):  # the fixes', else the registrations' displacement
            rows = [f for f in track if f[0] >= self._window[0][0]]  # those of the window
            velocity = mean_velocity([f[0] for f in rows], [f[1] for f in rows], [f[2] for f in rows])
            if moved(velocity):
                break
        self.moving = moved(velocity)
        if not (steady or self.moving):
            return
        force = quaternion_rotate(self.q_bi, mean_accel)
        if self.moving:  # a drive, steady or shaking: its mean rate is the turn, not a bias
            self.gyro_bias = np.zeros(3)
            force = gravity_in_motion(
                force, quaternion_rotate(self.q_bi, mean_gyro), float(np.linalg.norm(velocity[0]))
            )
        else:
            self.gyro_bias = mean_gyro
        roll, pitch = roll_pitch_from_gravity(force)
        self._q_base = quaternion_from_rpy(roll, pitch, 0.0)

    def add_fix(self, fix: GnssPosition, antenna_lever_arm: np.ndarray | None = None) -> None:
        """A fix already converted and accepted (gnss.convert_fix); the lever arm (base_link) when TF gives it."""
        if antenna_lever_arm is not None:
            self.lever_arm = np.asarray(antenna_lever_arm, dtype=float)
        yaw_now = self._gyro_yaw()
        if self._fixes and yaw_now is not None:
            start_yaw = self._fixes[0][2]
            # A chord begun before the attitude was known, or along which the body turned, says nothing of now.
            if start_yaw is None or abs(wrap_angle(yaw_now - start_yaw)) > self.yaw_track_max_turn:
                self._fixes, self._fix_covariances = [], []
        self._fixes.append((float(fix.stamp), np.asarray(fix.position, dtype=float), yaw_now))
        self._fix_covariances.append(np.asarray(fix.covariance, dtype=float))
        cov = np.asarray(fix.covariance, dtype=float)
        self._recent.append((float(fix.stamp), np.asarray(fix.position, dtype=float), 0.5 * (cov[0, 0] + cov[1, 1])))
        while self._recent and self._recent[0][0] < fix.stamp - VELOCITY_WINDOW:
            self._recent.popleft()
        start_stamp, start, start_yaw = self._fixes[0]
        chord = fix.position - start
        if (
            yaw_now is not None
            and start_yaw is not None
            and np.hypot(chord[0], chord[1]) >= self.yaw_track_min_distance
        ):
            heading = float(np.arctan2(chord[1], chord[0]))
            self._track_yaw = float(wrap_angle(heading + 0.5 * wrap_angle(yaw_now - start_yaw)))
            self._track_gyro_yaw = yaw_now
            # The chord's direction error: the two ends' noise across it over its length (small-angle, first order).
            across = np.array([-np.sin(heading), np.cos(heading), 0.0])
            var = sum(float(across @ c @ across) for c in (self._fix_covariances[0], self._fix_covariances[-1]))
            self._track_yaw_std = float(np.arctan2(np.sqrt(var), np.hypot(chord[0], chord[1])))

    def add_registration(self, stamp: float, transform: np.ndarray, covariance: np.ndarray) -> None:
        """An NDT registration of a cloud before the start: map <- base_link (4, 4), its (6, 6) covariance (position
        first). The first one, from the given pose, is only the start of the next (it converged from a guess that
        may be decimetres off: its displacement would look like motion); each later one counts."""
        first = self._last_registration is None
        self._last_registration = np.asarray(transform, dtype=float).copy()
        self._last_registration_at = (float(stamp), self._gyro_yaw())
        if first:
            return
        cov = np.asarray(covariance, dtype=float)
        self._registered.append((float(stamp), self._last_registration[:3, 3].copy(), 0.5 * (cov[0, 0] + cov[1, 1])))
        while self._registered and self._registered[0][0] < stamp - VELOCITY_WINDOW:
            self._registered.popleft()

    def registration_start(self) -> np.ndarray | None:
        """(4, 4) map <- base_link to register a cloud from before the start: the latest registration, else the
        given pose (roll and pitch from gravity once known, else level); None without a given pose (a start from
        GNSS has the fixes' displacement)."""
        if self._last_registration is not None:
            return self._last_registration
        if self._given is None:
            return None
        roll, pitch = (0.0, 0.0) if self._q_base is None else rpy_from_quaternion(self._q_base)[:2]
        start = np.eye(4)
        start[:3, :3] = quaternion_to_matrix(quaternion_from_rpy(float(roll), float(pitch), self._given[1]))
        start[:3, 3] = self._given[0]
        return start

    def set_initial_pose(self, position: np.ndarray, orientation: np.ndarray) -> None:
        """A given base_link pose in the world: its position and yaw are used; roll and pitch come from gravity."""
        yaw = float(rpy_from_quaternion(orientation)[2])
        self._given = (np.asarray(position, dtype=float), yaw)

    def set_initial_velocity(self, velocity: np.ndarray | None) -> None:
        """A given base_link velocity (3,) m/s in the world (e.g. a global search's committed hypothesis's), used
        when neither fixes nor registrations give one (with initial_velocity_std, as the zero guess)."""
        self._given_velocity = None if velocity is None else np.asarray(velocity, dtype=float).reshape(3).copy()

    def set_yaw(self, yaw: float, source: str) -> None:
        """A yaw (rad, base_link in the world) found by the caller, e.g. "ndt_yaw_sweep"."""
        self._caller_yaw = (float(yaw), source)

    # -- output ---------------------------------------------------------------------------------------------

    @property
    def attitude_ready(self) -> bool:
        return self._q_base is not None

    def waiting_for(self) -> str:
        """What is missing, for the status line; "" when `result()` has a state."""
        if self._q_base is None:
            return (
                f"waiting for the IMU to stand still for {self.still.window:g} s, or for GNSS fixes that show motion "
                "(roll, pitch)"
            )
        if self._given is None and self._caller_yaw is None and self._track_yaw is None:
            return (
                "waiting for yaw: give an initial pose, or drive straight for "
                f"{self.yaw_track_min_distance:g} m with GNSS"
            )
        if self._given is None and not self._fixes:
            return "waiting for a valid GNSS fix (position)"
        return ""

    def result(self) -> InitialState | None:
        if self.waiting_for():
            return None
        if self._given is not None:
            yaw, yaw_source = self._given[1], "initial_pose"
        elif self._caller_yaw is not None:
            yaw, yaw_source = self._caller_yaw[0], f"caller: {self._caller_yaw[1]}"
        else:
            yaw, yaw_source = self._track_yaw + wrap_angle(self._gyro_yaw() - self._track_gyro_yaw), "gnss_track"
        # Turn the gyro-carried attitude about the world's z so that its yaw is the chosen one.
        q = quaternion_multiply(quaternion_from_rpy(0.0, 0.0, yaw - self._gyro_yaw()), self._q_base)
        q = q / np.linalg.norm(q)
        position_covariance = None
        registered = None
        if self._given is not None and self._last_registration is not None:
            # The given yaw refined by the registrations from it, with or without fixes: a yaw 0.1 rad off left to
            # the filter's first registration stopped in a local optimum 0.0075 rad from it (upside_down_imu of
            # tests/test_3d_matrix.py), was fused as converged, and the true yaw was refused for 2 s after.
            yaw, registered = self._registered_pose()
            q = quaternion_multiply(quaternion_from_rpy(0.0, 0.0, yaw - self._gyro_yaw()), self._q_base)
            q = q / np.linalg.norm(q)
        if registered is not None and not self._fixes:
            position, position_source = registered, "ndt_registration"
        elif self._given is not None and not self._fixes:  # a planar pose (z = 0): a fix, when there is one, is better
            position, position_source = self._given[0].copy(), "initial_pose"
        else:
            position, position_source = self._fixes[-1][1] - quaternion_rotate(q, self.lever_arm), "gnss"
            position_covariance = self._fix_covariances[-1].copy()
        from_track = yaw_source == "gnss_track"
        fit = self._fix_velocity()
        velocity, velocity_std = (np.zeros(3), None) if fit is None else (fit[0], float(np.sqrt(fit[1][0, 0])))
        if fit is None and self._given_velocity is not None:
            velocity = self._given_velocity.copy()
        return InitialState(
            stamp=float(self._imu_stamp),
            position=position,
            orientation=q,
            velocity=velocity,
            gyro_bias=self.gyro_bias.copy(),
            yaw_source=yaw_source,
            position_source=position_source,
            yaw_std=self._track_yaw_std if from_track else None,
            position_covariance=position_covariance,
            velocity_std=velocity_std,
            moving=self.moving,
        )

    def sweep_origin(self) -> tuple[np.ndarray, float, float] | None:
        """(base_link position (3,) m, roll, pitch rad) to sweep yaws from, once the attitude and a fix are known and
        no other yaw source has spoken; None otherwise. The lever arm is taken out at yaw 0: the horizontal error,
        at most its horizontal length, is left to the registration."""
        if self._q_base is None or not self._fixes or self._given is not None or self._caller_yaw is not None:
            return None
        roll, pitch, _ = rpy_from_quaternion(self._q_base)
        level = quaternion_from_rpy(float(roll), float(pitch), 0.0)
        return self._fixes[-1][1] - quaternion_rotate(level, self.lever_arm), float(roll), float(pitch)

    def _registered_pose(self) -> tuple[float, np.ndarray]:
        """(yaw rad, position (3,) m) of base_link now from the latest registration: a drive started in motion has
        left the given pose behind (1 m at 1 m/s over a 1 s still window, and a turn's yaw with it), so its yaw is
        carried to now by the gyro and its position by the registrations' velocity."""
        stamp, gyro_yaw = self._last_registration_at
        rotation = self._last_registration[:3, :3]
        yaw = float(np.arctan2(rotation[1, 0], rotation[0, 0]))  # R = Rz Ry Rx
        if gyro_yaw is not None:
            yaw += wrap_angle(self._gyro_yaw() - gyro_yaw)
        fit = self._fix_velocity()
        velocity = np.zeros(3) if fit is None else fit[0]
        return yaw, self._last_registration[:3, 3] + velocity * (self._imu_stamp - stamp)

    def _fix_velocity(self) -> tuple[np.ndarray, np.ndarray] | None:
        """fix_motion.fix_velocity of the recent fixes, else of the recent registrations."""
        fixes = list(self._recent) if len(self._recent) >= 2 else list(self._registered)
        if len(fixes) < 2:
            return None
        return fix_velocity([f[0] for f in fixes], [f[1] for f in fixes], [f[2] for f in fixes])

    def _gyro_yaw(self) -> float | None:
        return None if self._q_base is None else float(rpy_from_quaternion(self._q_base)[2])


def imu_orientation(base_orientation: np.ndarray, mount_rotation: np.ndarray) -> np.ndarray:
    """world <- imu = (world <- base) (base <- imu)."""
    return quaternion_multiply(base_orientation, mount_rotation)


def base_orientation(imu_orientation_: np.ndarray, mount_rotation: np.ndarray) -> np.ndarray:
    """world <- base = (world <- imu) (base <- imu)^-1."""
    return quaternion_multiply(imu_orientation_, quaternion_conjugate(mount_rotation))

"""What a simulate3d world varies beyond its seed: the drive, the IMU mount and biases, the odometry, the ground.

Each field's default is the world simulate3d always made (and the bundled sample is), so `Scenario3d()` changes
no byte of it. The ranges are what the 3D accuracy matrix needs (issue 17: speeds to 3 m/s, whose 3 m corners turn
at 1 rad/s; accelerometer biases to 0.1 m/s^2, gyro biases to 0.005 rad/s, odometry yaw drift to 0.01 rad/s), with
room above; `check` rejects the rest in one line naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from prism_loc.errors import UserError
from prism_loc.sim3d.recording import Mount
from prism_loc.sim3d.sensors import ImuModel
from prism_loc.sim3d.world import RAMP_LENGTH, YARD_HEIGHT, Ground

IMU_MOUNT = Mount("imu", np.array([0.05, -0.02, 0.25]), Rotation.from_euler("z", np.pi / 2).as_matrix())


@dataclass(frozen=True)
class Scenario3d:
    speed: float = 1.0  # m/s cruising
    start_speed: float = 0.0  # m/s at t = 0; above 0 the drive starts in motion (no still second)
    imu_xyz: tuple[float, float, float] | None = None  # m, imu in base_link (None: IMU_MOUNT's)
    imu_rpy_deg: tuple[float, float, float] | None = None  # deg, roll pitch yaw of imu in base_link (None: 0 0 90)
    gyro_bias: tuple[float, float, float] | None = None  # rad/s, per axis of the imu frame (None: drawn, 0.003 std)
    accel_bias: tuple[float, float, float] | None = None  # m/s^2 (None: drawn, 0.05 std)
    odom_yaw_drift: float = 0.0  # rad/s the wheel odometry turns more than the truth
    yard_height: float = YARD_HEIGHT  # m, the platform the ramp climbs to
    ramp_length: float = RAMP_LENGTH  # m
    open_east_of: float | None = None  # m: no buildings, pillars or trees east of this x (a sparse open area)
    gnss_rate_hz: float = 5.0  # Hz
    initial_pose: bool = True  # False: no /initialpose in the log
    # A realistic IMU (sensors.py's module docstring): means over the sample period, and white vibration noise of
    # these densities at or above vibration_full_speed, ramping in linearly with speed from 0 at rest.
    imu_averaged: bool = False
    accel_vibration_density: float = 0.0  # m/s^2/sqrt(Hz); fusion3d's default accel_noise_density is 0.02
    gyro_vibration_density: float = 0.0  # rad/s/sqrt(Hz); fusion3d's default gyro_noise_density is 0.002
    vibration_full_speed: float = 1.0  # m/s

    def check(self) -> None:
        def bad(name: str, expected: str) -> UserError:
            return UserError(f"{name}: expected {expected}, got {getattr(self, name)!r}")

        if not 0.1 <= self.speed <= 5.0:
            raise bad("speed", "0.1 to 5 m/s")
        if not 0.0 <= self.start_speed <= 5.0:
            raise bad("start_speed", "0 to 5 m/s")
        for name, limit, unit in (("gyro_bias", 0.05, "rad/s"), ("accel_bias", 1.0, "m/s^2")):
            value = getattr(self, name)
            if value is not None and (len(value) != 3 or not np.all(np.abs(value) <= limit)):
                raise bad(name, f"three values within +-{limit:g} {unit}")
        for name, limit in (("imu_xyz", 2.0), ("imu_rpy_deg", 180.0)):
            value = getattr(self, name)
            if value is not None and (len(value) != 3 or not np.all(np.abs(value) <= limit)):
                raise bad(name, f"three values within +-{limit:g}")
        if not abs(self.odom_yaw_drift) <= 0.1:
            raise bad("odom_yaw_drift", "-0.1 to 0.1 rad/s")
        if not 0.0 <= self.yard_height <= 3.0:
            raise bad("yard_height", "0 to 3 m")
        if not 2.0 <= self.ramp_length <= 12.0:
            raise bad("ramp_length", "2 to 12 m")
        if self.open_east_of is not None and not -20.0 <= self.open_east_of <= 20.0:
            raise bad("open_east_of", "-20 to 20 m (the world's x extent)")
        if not 0.2 <= self.gnss_rate_hz <= 20.0:
            raise bad("gnss_rate_hz", "0.2 to 20 Hz")
        if not 0.0 <= self.accel_vibration_density <= 1.0:
            raise bad("accel_vibration_density", "0 to 1 m/s^2/sqrt(Hz)")
        if not 0.0 <= self.gyro_vibration_density <= 0.1:
            raise bad("gyro_vibration_density", "0 to 0.1 rad/s/sqrt(Hz)")
        if not 0.1 <= self.vibration_full_speed <= 5.0:
            raise bad("vibration_full_speed", "0.1 to 5 m/s")

    def imu_model(self) -> ImuModel:
        return ImuModel(
            gyro_bias=self.gyro_bias,
            accel_bias=self.accel_bias,
            averaged=self.imu_averaged,
            accel_vibration_density=self.accel_vibration_density,
            gyro_vibration_density=self.gyro_vibration_density,
            vibration_full_speed=self.vibration_full_speed,
        )

    def ground(self) -> Ground:
        return Ground(ramp_length=self.ramp_length, yard_height=self.yard_height)

    def imu_mount(self) -> Mount:
        if self.imu_xyz is None and self.imu_rpy_deg is None:
            return IMU_MOUNT  # the very matrix the sample was made with
        xyz = IMU_MOUNT.translation if self.imu_xyz is None else np.array(self.imu_xyz, dtype=float)
        rpy = (0.0, 0.0, 90.0) if self.imu_rpy_deg is None else self.imu_rpy_deg
        return Mount("imu", xyz, Rotation.from_euler("xyz", rpy, degrees=True).as_matrix())

    def changed(self) -> dict:
        """The fields that differ from the defaults, for world.yaml (empty for the default world)."""
        default = Scenario3d()
        return {
            f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) != getattr(default, f.name)
        }

"""KITTI IMU + GPS (../shared/data/kitti-imu-gps/, from gtsam's Data/) as a ROS 2 MCAP that fusion3d replays.

The data: `KittiEquivBiasedImu.txt.gz` (Time dt accelX..Z omegaX..Z, 100 Hz, biased), `KittiGps_converted.txt`
(Time, X, Y, Z at 1 Hz, already local metres: no latitude / longitude), and `KittiEquivBiasedImu_metadata.txt`
(body_P_sensor BodyPtx..BodyPrz = 0, i.e. the IMU is the body; AccelerometerSigma, GyroscopeSigma,
AccelerometerBiasSigma, GyroscopeBiasSigma as gtsam's continuous-time sigmas; AverageDeltaT s).

What the log holds:
- `/tf_static`: base_link -> imu_link, identity (the metadata's body_P_sensor is zero). KITTI's OXTS RT3003 axes
  are x forward, y left, z up (Geiger et al. 2013, fig. 3): base_link's REP-103 axes, so the mount is identity.
- `/imu` (sensor_msgs/Imu, frame imu_link): no orientation (orientation_covariance[0] = -1, as the message
  definition says for "no estimate"); the angular velocity and linear acceleration covariances are the metadata's
  white-noise densities turned into one sample's variance: sigma_d^2 = n^2 / dt with dt = AverageDeltaT (the
  inverse of Solà 2017 eq. 271's integration of a density over dt).
- `/gnss` (sensor_msgs/NavSatFix, frame imu_link: the OXTS reports its own IMU point): each local fix taken as ENU
  around a chosen datum and turned into WGS84 by pymap3d.enu2geodetic, status 2 (GBAS), service 1 (GPS), covariance
  type 2 (diagonal known) with the stated standard deviations (the data carries none). fusion3d converts back around
  the same datum (geodetic2enu), so the world frame is the data's local frame to the round trip's precision (nm).
  The fixes in the withheld window are left out of /gnss.
- `/ground_truth` (geometry_msgs/PoseStamped, frame map): every GPS position, the withheld ones included. It is the
  only reference the data has: positions are the GPS's own (not an independent truth); orientation is the yaw of the
  track's course over ground (central difference of the neighbouring fixes, held while the car moves less than
  MIN_COURSE_DISTANCE between them), roll and pitch zero: no measured attitude.
- `/withheld_fixes` (PoseStamped, frame map): the fixes dropped from /gnss, to measure the IMU-only drift against.

Run as a script: `python tests/real_data/kitti_to_mcap.py ../shared/data/kitti-imu-gps OUT.mcap`.
"""

from __future__ import annotations

import argparse
import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d

from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.messages import Imu, NavSatFix, PoseStamped, TFMessage, Transform

IMU_FILE = "KittiEquivBiasedImu.txt.gz"
GPS_FILE = "KittiGps_converted.txt"
METADATA_FILE = "KittiEquivBiasedImu_metadata.txt"

# A chosen ENU datum near Karlsruhe, where KITTI was recorded (deg, deg, m ellipsoidal). Any datum would do: the
# fixes are generated around it and fusion3d must be given the same one (datum_latitude / _longitude / _altitude).
DATUM = (49.011, 8.4164, 115.0)
GNSS_HORIZONTAL_STD = 0.3  # m, stated by us: the data gives no accuracy
GNSS_VERTICAL_STD = 0.6  # m, twice the horizontal, as GNSS vertical errors usually are
WITHHELD_DURATION = 10.0  # s of fixes dropped from /gnss in the middle of the drive
MIN_COURSE_DISTANCE = 0.5  # m between neighbouring fixes below which the course over ground is not trusted
STATUS_GBAS, SERVICE_GPS, COVARIANCE_TYPE_DIAGONAL_KNOWN = 2, 1, 2  # sensor_msgs/NavSatStatus, NavSatFix


@dataclass(frozen=True)
class KittiData:
    imu_stamps: np.ndarray  # (N,) s
    accel: np.ndarray  # (N, 3) m/s^2, specific force in imu_link
    gyro: np.ndarray  # (N, 3) rad/s, imu_link
    gps_stamps: np.ndarray  # (M,) s
    gps_positions: np.ndarray  # (M, 3) m, local frame (taken as ENU around the datum)
    metadata: dict[str, float]  # the metadata file's names -> values


@dataclass(frozen=True)
class KittiLog:
    path: Path
    datum: tuple[float, float, float]  # deg, deg, m
    window: tuple[float, float]  # s, [start, end) of the withheld fixes
    withheld_stamps: np.ndarray  # (K,) s
    withheld_positions: np.ndarray  # (K, 3) m
    gnss_fixes: int  # written on /gnss
    counts: dict[str, int]  # messages per topic

    def overrides(self) -> list[str]:
        """The `--set` values fusion3d needs for this log: the datum the fixes were made around."""
        lat, lon, alt = self.datum
        return [f"datum_latitude={lat!r}", f"datum_longitude={lon!r}", f"datum_altitude={alt!r}"]


def read_kitti(folder: str | Path) -> KittiData:
    folder = Path(folder)
    with gzip.open(folder / IMU_FILE, "rt") as f:
        imu = np.loadtxt(f, skiprows=1)
    gps = np.loadtxt(folder / GPS_FILE, skiprows=1, delimiter=",", ndmin=2)
    names, values = (folder / METADATA_FILE).read_text().split("\n")[:2]
    metadata = dict(zip(names.split(), (float(v) for v in values.split()), strict=True))
    return KittiData(imu[:, 0], imu[:, 2:5], imu[:, 5:8], gps[:, 0], gps[:, 1:4], metadata)


def middle_window(stamps: np.ndarray, duration: float = WITHHELD_DURATION) -> tuple[float, float]:
    """[start, end) of `duration` s centred on the middle of the stamps' span."""
    middle = 0.5 * (float(stamps[0]) + float(stamps[-1]))
    return middle - 0.5 * duration, middle + 0.5 * duration


def course_yaw(positions: np.ndarray) -> np.ndarray:
    """(M,) rad: the heading of the horizontal track at each fix (central difference), held where it barely moves."""
    xy = np.asarray(positions, dtype=float)[:, :2]
    ahead = np.vstack([xy[1:], xy[-1:]]) - np.vstack([xy[:1], xy[:-1]])
    yaw = np.zeros(len(xy))
    last = 0.0
    moving = np.flatnonzero(np.hypot(ahead[:, 0], ahead[:, 1]) >= MIN_COURSE_DISTANCE)
    if len(moving):
        last = float(np.arctan2(ahead[moving[0], 1], ahead[moving[0], 0]))  # before the first move: its heading
    for k, (dx, dy) in enumerate(ahead):
        if np.hypot(dx, dy) >= MIN_COURSE_DISTANCE:
            last = float(np.arctan2(dy, dx))
        yaw[k] = last
    return yaw


def _yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(0.5 * yaw), np.cos(0.5 * yaw)])


def _diagonal(variance: float) -> np.ndarray:
    return np.eye(3) * variance


def convert(
    folder: str | Path,
    out_path: str | Path,
    datum: tuple[float, float, float] = DATUM,
    horizontal_std: float = GNSS_HORIZONTAL_STD,
    vertical_std: float = GNSS_VERTICAL_STD,
    withheld_duration: float = WITHHELD_DURATION,
) -> KittiLog:
    """Write the MCAP at `out_path` (see the module docstring); `withheld_duration` 0 keeps every fix on /gnss."""
    data = read_kitti(folder)
    meta = data.metadata
    dt = meta["AverageDeltaT"]  # s
    gyro_cov = _diagonal(meta["GyroscopeSigma"] ** 2 / dt)  # (rad/s)^2 per sample: n^2 / dt
    accel_cov = _diagonal(meta["AccelerometerSigma"] ** 2 / dt)  # (m/s^2)^2 per sample
    no_orientation = np.zeros((3, 3))
    no_orientation[0, 0] = -1.0  # sensor_msgs/Imu: "-1 in element 0" = no orientation estimate
    mount = np.array([meta[k] for k in ("BodyPtx", "BodyPty", "BodyPtz", "BodyPrx", "BodyPry", "BodyPrz")])
    if np.any(mount != 0.0):
        raise ValueError(f"{METADATA_FILE}: body_P_sensor {mount.tolist()}: this converter writes identity only")

    window = middle_window(data.gps_stamps, withheld_duration) if withheld_duration > 0 else (np.inf, np.inf)
    withheld = (data.gps_stamps >= window[0]) & (data.gps_stamps < window[1])
    lat, lon, alt = pymap3d.enu2geodetic(*data.gps_positions.T, *datum)
    fix_cov = np.diag([horizontal_std**2, horizontal_std**2, vertical_std**2])
    yaw = course_yaw(data.gps_positions)

    messages: list[tuple[float, int, str, object]] = []  # (stamp, order, topic, message)
    t0 = float(min(data.imu_stamps[0], data.gps_stamps[0]))
    identity = Transform(t0, "base_link", "imu_link", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    messages.append((t0, 0, "/tf_static", TFMessage([identity], static=True)))
    for stamp, accel, gyro in zip(data.imu_stamps, data.accel, data.gyro, strict=True):
        imu = Imu(
            float(stamp), "imu_link", np.array([0.0, 0.0, 0.0, 1.0]), gyro.copy(), accel.copy(),
            no_orientation, gyro_cov, accel_cov,
        )  # fmt: skip
        messages.append((float(stamp), 1, "/imu", imu))
    for k, stamp in enumerate(data.gps_stamps):
        stamp = float(stamp)
        pose = PoseStamped(stamp, "map", data.gps_positions[k].copy(), _yaw_quaternion(yaw[k]))
        messages.append((stamp, 3, "/ground_truth", pose))
        if withheld[k]:
            messages.append((stamp, 4, "/withheld_fixes", pose))
            continue
        fix = NavSatFix(
            stamp, "imu_link", float(lat[k]), float(lon[k]), float(alt[k]), STATUS_GBAS, SERVICE_GPS,
            fix_cov, COVARIANCE_TYPE_DIAGONAL_KNOWN,
        )  # fmt: skip
        messages.append((stamp, 2, "/gnss", fix))
    messages.sort(key=lambda m: (m[0], m[1]))
    out_path = Path(out_path)
    with Ros2McapWriter(out_path) as writer:
        for stamp, _order, topic, msg in messages:
            writer.write(topic, msg, log_time=stamp)
        counts = dict(writer.counts)
    return KittiLog(
        out_path,
        tuple(float(v) for v in datum),
        window,
        data.gps_stamps[withheld].copy(),
        data.gps_positions[withheld].copy(),
        int(np.count_nonzero(~withheld)),
        counts,
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="KITTI IMU + GPS (gtsam's Data/) to a ROS 2 MCAP for fusion3d")
    parser.add_argument("folder", help="the kitti-imu-gps folder")
    parser.add_argument("out", help="the .mcap to write")
    parser.add_argument("--withhold", type=float, default=WITHHELD_DURATION, help="s of fixes dropped mid-drive")
    args = parser.parse_args(argv)
    log = convert(args.folder, args.out, withheld_duration=args.withhold)
    print(f"{log.path}: {log.counts}; withheld {len(log.withheld_stamps)} fixes in [{log.window[0]:.3f}, "
          f"{log.window[1]:.3f}) s; fusion3d needs --set {' --set '.join(log.overrides())}")  # fmt: skip


if __name__ == "__main__":
    main()

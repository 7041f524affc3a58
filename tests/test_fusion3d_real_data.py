"""fusion3d (IMU + GNSS, no map) on real data recorded by others (../shared/data, see its README).

1. KITTI IMU (100 Hz, biased) + GPS (1 Hz, local metres), converted by tests/real_data/kitti_to_mcap.py into
   tmp_path with 10 s of fixes withheld mid-drive: the drift over the gap against the withheld fixes, and the error
   against the fixes where they are fused. The fixes are the only reference (not an independent truth).
2. robot_localization's husky_test1 (ROS 2 MCAP): /imu/data 30 Hz mounted rotated with no TF, /fix 2.5 Hz SBAS: the
   estimate stays near the fixes for the whole bag and comes out level once the mount is given.

Both start in motion: neither log has a second in which the IMU is still by fusion3d's default thresholds (KITTI:
the quietest 1 s window has an accelerometer axis at 0.092 m/s^2 std, a stop at a junction included; the Husky drives
from its first message), so both loosen `still_accel_std_max` / `still_gyro_std_max`; the attitude is then taken from
the mean specific force of a window in motion (see the README numbers for what that costs).

The KITTI log has no odometry, and `Session` refuses a log without an Odometry topic or an odom -> base TF
(evaluation.topics.find_odometry), even for fusion3d, which does not read odometry: the KITTI run therefore drives
`Fusion3dLocalizer` through `Replay` as the session would (tf_static first, then messages in stamp order); the Husky
bag has wheel odometry and goes through `open_session`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from real_data.kitti_to_mcap import convert

from prism_loc import params as P
from prism_loc.fusion3d.gnss import Datum
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.fusion3d.so3 import rpy_from_quaternion
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay
from prism_loc.open_session import open_session
from prism_loc.session import REORDER_WINDOW

# The KITTI metadata's continuous-time sigmas (KittiEquivBiasedImu_metadata.txt), as fusion3d's densities.
KITTI_OVERRIDES = [
    "accel_noise_density=0.01",
    "gyro_noise_density=0.000175",
    "accel_bias_random_walk=0.000167",
    "gyro_bias_random_walk=0.00000291",
    # No still second in the drive (module docstring): the first 1 s window under these is taken, in motion.
    "still_accel_std_max=0.12",
    "still_gyro_std_max=0.015",
    # Gate open: at the sharp turn at ~200-205 s the accelerometer's specific force is ~0.2-0.3 m/s^2 short of what
    # the GPS track's centripetal acceleration implies (mean |f| 9.80 m/s^2 over 202-205 s where a level turn at the
    # GPS's v * yaw rate needs ~9.95-10.1), so the filter, held to the metadata's white-noise densities, dead-reckons
    # its vertical velocity to -0.7 m/s at 0.04 m/s std; with the gate (0.999) it then refuses every later fix and
    # diverges (README "fusion3d on real data"). The GPS here has no outliers to gate.
    "gate_probability=1",
]
# husky_test1: gravity reads on the IMU's +y, its gyro y follows the wheel odometry's yaw rate (correlation +0.86)
# and its accelerometer z follows minus the wheels' forward acceleration (-0.46): imu y = base up, imu z = base
# backward, imu x = base right, i.e. base_link <- imu = Rz(-pi/2) Rx(pi/2) (REP-103 rpy 1.5708, 0, -1.5708).
HUSKY_MOUNT = ["imu_mount_roll=1.5707963", "imu_mount_pitch=0", "imu_mount_yaw=-1.5707963"]
HUSKY_OVERRIDES = [
    "gnss_min_status=1",  # every fix is SBAS (status 1); the default 0 would also admit them, 2 none
    "datum_from_first_fix=true",  # no datum is known for this bag
    # Driving from the first message on grass: 1 s windows have up to 0.75 m/s^2 std; the gyro's noise alone is
    # 0.02 rad/s (its covariance in the messages: 0.0004 rad^2/s^2).
    "still_accel_std_max=1.0",
    "still_gyro_std_max=0.15",
    # The gyro-carried yaw drifts with the bias of a window in motion: at 0.1 rad the 5 m chord restarts for ever.
    "yaw_track_max_turn=0.5",
]


@dataclass
class Track:
    """The estimate at every IMU sample once started: stamps (K,), positions (K, 3), orientations (K, 4)."""

    stamps: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    diagnostics: dict[str, float]

    def position_at(self, stamps: np.ndarray) -> np.ndarray:
        """(M, 3) linearly interpolated between IMU samples (10 ms apart on KITTI)."""
        return np.column_stack([np.interp(stamps, self.stamps, self.positions[:, k]) for k in range(3)])


def _collect(states) -> Track:
    rows = [(s.stamp, *s.position, *s.orientation) for s in states if s.initialized]
    arr = np.array(rows, dtype=float).reshape(-1, 8)
    return Track(arr[:, 0], arr[:, 1:4], arr[:, 4:8], {})


def run_replay(log_path, params: Fusion3dParams, imu_topic: str, gnss_topic: str, every: int = 1) -> Track:
    """The localizer over the log as `Session` feeds it (static TF first, stamp order), without a Session; the
    state read at every `every`-th IMU sample (a lerp over 0.1 s at KITTI's <= 2 m/s^2 errs by a dt^2 / 8 = 2.5 mm)."""
    reader = open_log(log_path)
    localizer = Fusion3dLocalizer(params)
    for transform in reader.static_transforms():
        localizer.add_transform(transform, static=True)
    states = []
    count = 0
    for message in Replay(reader, [imu_topic, gnss_topic], reorder_window=REORDER_WINDOW):
        if message.topic == imu_topic:
            localizer.add_imu(message.msg)
            count += 1
            if count % every == 0:
                states.append(localizer.state())
        else:
            localizer.add_gnss(message.msg)
    track = _collect(states)
    track.diagnostics = localizer.state().diagnostics
    return track


def run_session(session, imu_topic: str) -> Track:
    states = []
    while (step := session.step()) is not None:
        if step.topic == imu_topic:
            states.append(session.estimator.state())
    track = _collect(states)
    track.diagnostics = session.estimator.state().diagnostics
    return track


@pytest.fixture(scope="module")
def kitti(shared_data, tmp_path_factory):
    folder = shared_data / "kitti-imu-gps"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    log = convert(folder, tmp_path_factory.mktemp("kitti") / "kitti.mcap")
    params = P.with_overrides(Fusion3dParams(), log.overrides() + KITTI_OVERRIDES)
    return log, run_replay(log.path, params, "/imu", "/gnss", every=10)


def kitti_errors(log, track: Track) -> dict[str, float]:
    """Drift over the gap (3D, m) against the withheld fixes, and the error against the fused fixes."""
    reader = open_log(log.path)
    fixes = np.array([[m.msg.stamp, *m.msg.position] for m in reader.messages(["/ground_truth"])])
    started = track.stamps[0]
    fixes = fixes[fixes[:, 0] >= started]
    estimate = track.position_at(fixes[:, 0])
    error = np.linalg.norm(estimate - fixes[:, 1:4], axis=1)
    withheld = np.isin(fixes[:, 0], log.withheld_stamps)
    present = ~withheld
    return {
        "start_after_s": float(started - reader.index.start),
        "gap_max_m": float(error[withheld].max()),
        "gap_end_m": float(error[withheld][-1]),
        "present_rms_m": float(np.sqrt(np.mean(error[present] ** 2))),
        "present_max_m": float(error[present].max()),
        "present_max_xy_m": float(np.linalg.norm(estimate[present, :2] - fixes[present, 1:3], axis=1).max()),
    }


def test_kitti_log_holds_what_the_converter_says(kitti):
    log, _ = kitti
    # 470 fixes at 1 Hz, 10 of them in the 10 s window; 46,968 IMU rows (the data's README).
    assert log.counts == {"/tf_static": 1, "/imu": 46968, "/gnss": 460, "/ground_truth": 470, "/withheld_fixes": 10}
    assert log.window[1] - log.window[0] == pytest.approx(10.0)
    reader = open_log(log.path)
    gnss_stamps = np.array([m.msg.stamp for m in reader.messages(["/gnss"])])
    assert not np.isin(gnss_stamps, log.withheld_stamps).any()


def test_kitti_drift_over_withheld_gps_and_error_with_it(kitti):
    log, track = kitti
    errors = kitti_errors(log, track)
    assert track.diagnostics["gnss_fused"] >= 400  # of 460: all from the start (at ~39 s) on
    # Measured on this tree (IMU + GNSS, the overrides above, the start velocity from the track's chord), bounds
    # ~1.5x: gap max 75.4 m = gap end 75.4 m (10 s of IMU only: the drift grows to the last withheld fix), RMS 5.22 m
    # where fixes are fused (the fixes right after the gap included).
    assert errors["gap_max_m"] < 113.0
    assert errors["gap_end_m"] < 113.0
    assert errors["present_rms_m"] < 7.8


@pytest.fixture(scope="module")
def husky(shared_data):
    path = shared_data / "robot-localization-bags" / "husky_test1.mcap"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    session = open_session(
        path,
        backend="fusion3d",
        overrides=HUSKY_OVERRIDES + HUSKY_MOUNT,
        topics={"imu": "/imu/data", "gnss": "/fix"},
    )
    return session, run_session(session, "/imu/data")


def test_husky_stays_near_the_fixes_for_the_whole_bag(husky):
    session, track = husky
    reader = open_log(session.log_path)
    fixes = np.array(
        [[m.msg.stamp, m.msg.latitude, m.msg.longitude, m.msg.altitude] for m in reader.messages(["/fix"])]
    )
    assert track.stamps[0] - reader.index.start < 30.0  # measured: starts 18.0 s in (yaw from the GNSS track)
    assert track.stamps[-1] > reader.index.end - 1.0
    datum = Datum(*fixes[0, 1:])  # datum_from_first_fix: the first fix is the origin
    enu = np.array([datum.to_enu(*f[1:]) for f in fixes])
    after = fixes[:, 0] >= track.stamps[0]
    estimate = track.position_at(fixes[after, 0])
    horizontal = np.linalg.norm(estimate[:, :2] - enu[after, :2], axis=1)
    # Measured: horizontal max 2.48 m, mean 0.65 m against fixes of 0.9 m std (their covariance); bounds ~1.5x.
    assert horizontal.max() < 3.7
    assert horizontal.mean() < 1.0
    assert track.diagnostics["gnss_rejected"] == 0


def test_husky_comes_out_level_with_the_mount(husky):
    _, track = husky
    rpy = np.array([rpy_from_quaternion(q) for q in track.orientations])
    # Measured: |roll| max 0.057 rad, |pitch| max 0.070 rad (medians 0.018, 0.011) on a field; without the mount the
    # IMU's +y gravity would read as a quarter turn. Bound ~1.5x of the larger.
    assert np.abs(rpy[:, 0]).max() < 0.105
    assert np.abs(rpy[:, 1]).max() < 0.105

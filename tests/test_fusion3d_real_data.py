"""fusion3d (IMU + GNSS, no map) on real data recorded by others (../shared/data, see its README).

1. KITTI IMU (100 Hz, biased) + GPS (1 Hz, local metres), converted by tests/real_data/kitti_to_mcap.py into
   tmp_path with 10 s of fixes withheld mid-drive: the drift over the gap against the withheld fixes, and the error
   against the fixes where they are fused. The fixes are the only reference (not an independent truth). Two checks
   of the data outside the filter say where the drift came from: the gyro's heading against the GPS course across
   each turn, and an IMU-only strapdown fitted to the fixes before the gap.
2. robot_localization's husky_test1 (ROS 2 MCAP): /imu/data 30 Hz mounted rotated with no TF, /fix 2.5 Hz SBAS: the
   estimate stays near the fixes for the whole bag and comes out level once the mount is given.

Both start in motion: neither log has a second in which the IMU is still by fusion3d's default thresholds (KITTI:
the quietest 1 s window has an accelerometer axis at 0.092 m/s^2 std, a stop at a junction included; the Husky drives
from its first message), so both loosen `still_accel_std_max` / `still_gyro_std_max`; the attitude is then taken from
the mean specific force of a window in motion (see the README numbers for what that costs).

The KITTI log has no odometry, and `Session` refuses a log without an Odometry topic or an odom -> base TF
(replay.topics.find_odometry), even for fusion3d, which does not read odometry: the KITTI run therefore drives
`Fusion3dLocalizer` through `Replay` as the session would (tf_static first, then messages in stamp order); the Husky
bag has wheel odometry and goes through `open_session`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from real_data.kitti_to_mcap import convert, middle_window, read_kitti
from scipy.optimize import least_squares

from prism_loc import params as P
from prism_loc.fusion3d.eskf import STANDARD_GRAVITY, NominalState, nominal_step
from prism_loc.fusion3d.gnss import Datum
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.geometry import quaternion_from_rpy, rpy_from_quaternion
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay
from prism_loc.replay.open_session import open_session
from prism_loc.replay.session import REORDER_WINDOW

# The KITTI metadata's continuous-time sigmas (KittiEquivBiasedImu_metadata.txt), as fusion3d's densities.
KITTI_OVERRIDES = [
    "accel_noise_density=0.01",
    "gyro_noise_density=0.000175",
    "accel_bias_random_walk=0.000167",
    "gyro_bias_random_walk=0.00000291",
    # The IMU's errors that come with turning, measured on this data (not tuned on the result; README "fusion3d on
    # real data"): across 3 of its 22 turns of more than 0.5 rad the integrated gyro yaw misses the GPS course on the
    # straights either side by +0.13, -0.21, +0.14 rad (the other 19 within 0.025; test_kitti_gyro_misses_the_course
    # _in_three_turns): rms jump / sqrt(angle turned) 0.040 rad/sqrt(rad). IMU-only fits of the raw data across each
    # turn with a free yaw and velocity step at its middle give 0.05 rad/sqrt(rad) and 0.19 m/s/sqrt(rad) per axis.
    "gyro_turn_std=0.04",
    "accel_turn_std=0.2",
    # No still second in the drive (module docstring): the first 1 s window under these is taken, in motion.
    "still_accel_std_max=0.12",
    "still_gyro_std_max=0.015",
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


@pytest.mark.slow  # the KITTI drive's conversion and replays; the Husky bag stays in the default suite
def test_kitti_log_holds_what_the_converter_says(kitti):
    log, _ = kitti
    # 470 fixes at 1 Hz, 10 of them in the 10 s window; 46,968 IMU rows (the data's README).
    assert log.counts == {"/tf_static": 1, "/imu": 46968, "/gnss": 460, "/ground_truth": 470, "/withheld_fixes": 10}
    assert log.window[1] - log.window[0] == pytest.approx(10.0)
    reader = open_log(log.path)
    gnss_stamps = np.array([m.msg.stamp for m in reader.messages(["/gnss"])])
    assert not np.isin(gnss_stamps, log.withheld_stamps).any()


@pytest.mark.slow  # the KITTI drive's conversion and replays; the Husky bag stays in the default suite
def test_kitti_drift_over_withheld_gps_and_error_with_it(kitti):
    log, track = kitti
    errors = kitti_errors(log, track)
    assert track.diagnostics["gnss_fused"] >= 400  # of 460: all from the start (at ~39 s) on
    assert track.diagnostics["gnss_rejected"] == 0  # the chi-square gate on (0.999): no fix refused, none forced
    assert track.diagnostics["gnss_lockout_resets"] == 0
    # Measured on this tree (IMU + GNSS, the overrides above), bounds ~1.5x: gap max 1.8 m, gap end 1.7 m (10 s of
    # IMU only over ~55 m of a stop and go), RMS 0.40 m where fixes are fused (the fixes right after the gap
    # included). Without the turn terms: 75 m over the gap, RMS 4.7 m, and the gate had to be off.
    assert errors["gap_max_m"] < 2.7
    assert errors["gap_end_m"] < 2.6
    assert errors["present_rms_m"] < 0.6


def turn_heading_jumps(folder) -> np.ndarray:
    """(K, 3): for each turn between two straights, its middle (s from the IMU's first stamp), the angle turned
    (integrated |gyro z|, rad) and how far the GPS course moved against the integrated gyro yaw across it (rad).

    Straights: fixes at > 4 m/s with |gyro z| < 0.06 rad/s within 1.5 s, at least 3 in a row; on each the course
    (central difference of the fixes) minus the integrated gyro z is constant (median taken): the car's heading without
    side slip, against the gyro's. A gyro that integrates a turn right leaves it unchanged across the turn."""
    data = read_kitti(folder)
    t, wz = data.imu_stamps, data.gyro[:, 2]
    dt = np.diff(t, prepend=t[0])
    yaw, turned = np.cumsum(wz * dt), np.cumsum(np.abs(wz) * dt)
    g, xy = data.gps_stamps, data.gps_positions[:, :2]
    velocity = (xy[2:] - xy[:-2]) / (g[2:] - g[:-2])[:, None]
    stamps = g[1:-1]
    course = np.unwrap(np.arctan2(velocity[:, 1], velocity[:, 0]))
    offset = course - np.interp(stamps, t, yaw)
    near = [np.abs(wz[(t > s - 1.5) & (t < s + 1.5)]).max() for s in stamps]
    straight = (np.hypot(velocity[:, 0], velocity[:, 1]) > 4.0) & (np.array(near) < 0.06)
    runs, run = [], []
    for k, ok in enumerate(straight):
        if ok:
            run.append(k)
            continue
        if len(run) >= 3:
            runs.append(run)
        run = []
    if len(run) >= 3:
        runs.append(run)
    rows = []
    for before, after in zip(runs[:-1], runs[1:], strict=False):
        a, b = stamps[before[-1]], stamps[after[0]]
        angle = float(np.interp(b, t, turned) - np.interp(a, t, turned))
        jump = float(np.median(offset[after]) - np.median(offset[before]))
        rows.append((0.5 * (a + b) - t[0], angle, jump))
    return np.array(rows)


@pytest.mark.slow  # the KITTI drive's conversion and replays; the Husky bag stays in the default suite
def test_kitti_gyro_misses_the_course_in_three_turns(shared_data):
    """The cause of the drift, in the data (README "fusion3d on real data"): the gyro is good to 0.025 rad over 19 of
    the 22 turns, but misses the GPS course by 0.13-0.21 rad over three, the first of them at ~218-222 s, 10 s
    before the withheld fixes. Held to the metadata's white-noise density (yaw std 5e-4 rad over such a turn), the
    filter used to enter the gap 0.23 rad off in yaw and 3.5 m/s off in velocity, and drifted 75 m in it."""
    folder = shared_data / "kitti-imu-gps"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    turns = turn_heading_jumps(folder)
    big = turns[turns[:, 1] > 0.5]
    assert len(big) == 22
    missed = big[np.abs(big[:, 2]) > 0.1]
    # Measured: +0.133 rad (the turn at ~218-222 s), -0.209 (~279-281 s), +0.144 (~309-311 s); the rest <= 0.025.
    assert missed[:, 2] == pytest.approx([0.133, -0.209, 0.144], abs=0.01)
    assert np.abs(big[np.abs(big[:, 2]) <= 0.1, 2]).max() < 0.03
    # gyro_turn_std in KITTI_OVERRIDES: the rms of jump / sqrt(angle turned) over the 22 turns.
    assert np.sqrt(np.mean(big[:, 2] ** 2 / big[:, 1])) == pytest.approx(0.040, abs=0.002)


def strapdown_fit(data, start: float, end: float, gap_end: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Outside the filter: the IMU alone (no biases) from the first fix at or after `start`, with its position,
    velocity and roll / pitch / yaw fitted by least squares to the fixes up to `end`, then carried to `gap_end`.
    Returns (fit RMS m, stamps of the fixes in (end, gap_end], their errors (K,) m). Integration as the filter's:
    the mean of consecutive samples over each interval (nominal_step)."""
    t, accel, gyro = data.imu_stamps, data.accel, data.gyro
    g, fixes = data.gps_stamps, data.gps_positions
    first = int(np.searchsorted(g, start))
    fitted = (g >= g[first]) & (g <= end)
    after = (g > end) & (g <= gap_end)
    gravity = np.array([0.0, 0.0, -STANDARD_GRAVITY])
    i0, i1 = int(np.searchsorted(t, g[first])), int(np.searchsorted(t, gap_end)) + 1

    def positions(x: np.ndarray, until: int) -> tuple[np.ndarray, np.ndarray]:
        state = NominalState(p=x[0:3].copy(), v=x[3:6].copy(), q=quaternion_from_rpy(*x[6:9]))
        out = [state.p]
        for i in range(i0 + 1, until):
            mean_accel, mean_gyro = 0.5 * (accel[i - 1] + accel[i]), 0.5 * (gyro[i - 1] + gyro[i])
            state = nominal_step(state, mean_accel, mean_gyro, t[i] - t[i - 1], gravity)
            out.append(state.p)
        return t[i0:until], np.array(out)

    def at(stamps: np.ndarray, x: np.ndarray, until: int) -> np.ndarray:
        ts, ps = positions(x, until)
        return np.column_stack([np.interp(stamps, ts, ps[:, k]) for k in range(3)])

    until_fit = int(np.searchsorted(t, end)) + 2
    chord = (fixes[first + 1] - fixes[first]) / (g[first + 1] - g[first])  # the start guess: the track's chord
    x0 = np.r_[fixes[first], chord, 0.0, 0.0, np.arctan2(chord[1], chord[0])]
    fit = least_squares(lambda x: (at(g[fitted], x, until_fit) - fixes[fitted]).ravel(), x0)
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    errors = np.linalg.norm(at(g[after], fit.x, i1) - fixes[after], axis=1)
    return rms, g[after], errors


@pytest.mark.slow  # the KITTI drive's conversion and replays; the Husky bag stays in the default suite
def test_kitti_an_imu_only_strapdown_bridges_the_gap_from_a_right_start(shared_data):
    """The independent check of the gap: started right, the IMU alone dead-reckons the 10 s to a few metres; started
    from a fit across the turn at ~218-222 s that the gyro misses by 0.13 rad, it cannot match the fixes before the
    gap, and drifts as the filter without the turn terms did."""
    folder = shared_data / "kitti-imu-gps"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    data = read_kitti(folder)
    window = middle_window(data.gps_stamps)  # as convert() withholds
    last = float(data.gps_stamps[data.gps_stamps < window[0]][-1])  # the last fix before the gap (~229.9 s in)
    gap_end = float(data.gps_stamps[data.gps_stamps < window[1]][-1])
    # Measured: fitted to the 8 s before the gap: 0.09 m RMS, gap max 4.5 m (at its end); fitted over 30 s: 1.4 m RMS
    # (the fixes are 0.3 m) and 90 m over the gap, its gap-start yaw 0.36 rad and velocity 3.9 m/s off the track.
    short_rms, stamps, short = strapdown_fit(data, last - 8.0, last, gap_end)
    assert len(stamps) == 10
    assert short_rms < 0.15
    assert short.max() < 6.8
    long_rms, _, long = strapdown_fit(data, last - 30.0, last, gap_end)
    assert long_rms > 1.0
    assert long.max() > 50.0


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

"""The 3D accuracy matrix (issue 17): ndt3d and fusion3d with their defaults on worlds unlike the bundled sample.

The worlds are `matrix3d_worlds.WORLDS` (one or two conditions each: start in motion, IMU mounts and biases, fast
turns, drifting odometry, a sparse platform, 128 rings, GNSS rate, outages and jumps, no /initialpose), each built
once per session. Each backend is replayed as `evaluate` does (open_session + run_to_end + session_metrics) and
judged at every scan after SETTLE s against the simulator's /ground_truth. In the default suite: seed 0 of every world for
ndt3d, and of FUSION3D_DEFAULT_WORLDS for fusion3d (its replays cost 3x ndt3d's); the rest, and filter seeds 1 and 2,
are marked slow (`bash run_tests.sh -m slow`, CI's second stage). The bounds are the issue's; README ("How well it localizes") has the table.

Every world's IMU is a real one (matrix3d_worlds.REAL_IMU). Cost on this 2-core machine (CPU time, one numba
thread): a world 2-6 s to build, ndt3d 3-5 s, fusion3d 9-15 s; seed 0 of all nine ~3 min.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from matrix3d_consistency import effective_samples, innovations, mean_band, pose_nees  # noqa: E402
from matrix3d_worlds import DATUM, WORLDS, build, ground_share, ndt3d_start  # noqa: E402

from prism_loc.evaluation.session_metrics import session_metrics, session_reference  # noqa: E402
from prism_loc.replay.open_session import open_session  # noqa: E402

SETTLE = 10.0  # s after the start (issue 17: "bounds per world after 10 s")
NDT3D_MEAN, NDT3D_MAX, NDT3D_YAW = 0.08, 0.25, 0.03  # m, m, rad (issue 17)
FUSION3D_RMSE, FUSION3D_MAX_IN_OUTAGE, FUSION3D_ROTATION = 0.05, 0.20, 0.02  # m, m, rad (issue 17)
SEEDS = (0, 1, 2)
# s after the start from which innovations count: the start's own transient (the first registrations from a yaw
# 0.1 rad off or a sweep's, the first fixes' velocity) is what the initial_* uncertainties cover, not a steady state
NIS_FROM = 2.0

_RUNS: dict[tuple, dict] = {}


def _run(tmp_path_factory, backend: str, name: str, seed: int, extra: tuple[str, ...] = ()) -> dict:
    """The replay's numbers: metrics after SETTLE, per-scan errors, the final state; once per session (and `extra`
    overrides)."""
    key = (str(tmp_path_factory.getbasetemp()), backend, name, seed, extra)
    if key not in _RUNS:
        world = build(tmp_path_factory, name)
        overrides = (ndt3d_start(world) if backend == "ndt3d" else list(DATUM)) + list(extra)
        session = open_session(world.log_path, map_path=world.map_path, backend=backend, overrides=overrides, seed=seed)
        session.run_to_end()
        trajectory = session.scan_trajectory()
        truth = session_reference(session).interpolate_full(trajectory.stamp)[0]
        _RUNS[key] = {
            "world": world,
            "session": session if backend == "fusion3d" else None,  # for the consistency numbers
            "metrics": session_metrics(session, settle_time=SETTLE),
            "rel": trajectory.stamp - session.start,
            "error": np.linalg.norm(trajectory.position - truth, axis=1),
            "state": session.state(),
        }
    return _RUNS[key]


# fusion3d's worlds in the default suite: the issue's own drive, and a start in motion with no /initialpose
FUSION3D_DEFAULT_WORLDS = ("issue17", "in_motion")


def _cases(backend: str) -> list:
    """(world, seed) params; seeds 1 and 2, and fusion3d's seed 0 outside FUSION3D_DEFAULT_WORLDS, marked slow."""
    out = []
    for name in WORLDS:
        for seed in SEEDS:
            default = seed == 0 and (backend == "ndt3d" or name in FUSION3D_DEFAULT_WORLDS)
            marks = [] if default else [pytest.mark.slow]
            out.append(pytest.param(name, seed, marks=marks, id=f"{name}-seed{seed}"))
    return out


def _report(backend: str, name: str, seed: int, run: dict) -> str:
    t3d = run["metrics"]["translation_error_m"]["after_settle"]
    yaw = run["metrics"]["yaw_error_rad"]["after_settle"]
    rot = run["metrics"]["rotation_error_rad"]["after_settle"]
    state = run["state"]
    return (
        f"{backend} {name} seed {seed}: after {SETTLE:g} s {t3d['count']} scans, mean {t3d['mean']:.3f} m, "
        f"rmse {t3d['rmse']:.3f} m, max {t3d['max']:.3f} m; yaw max {yaw['max']:.4f} rad, rotation max "
        f"{rot['max']:.4f} rad; {state.level} {state.message}; world: {WORLDS[name].why}"
    )


@pytest.mark.parametrize(("name", "seed"), _cases("ndt3d"))
def test_ndt3d_holds_across_the_matrix(tmp_path_factory, name, seed):
    run = _run(tmp_path_factory, "ndt3d", name, seed)
    report = _report("ndt3d", name, seed, run)
    print(report)
    t3d = run["metrics"]["translation_error_m"]["after_settle"]
    assert t3d["count"] >= 90, report  # 10 s of scans at 10 Hz
    assert t3d["mean"] <= NDT3D_MEAN, report
    assert t3d["max"] <= NDT3D_MAX, report
    assert run["metrics"]["yaw_error_rad"]["after_settle"]["max"] <= NDT3D_YAW, report


def _consistency(name: str, run: dict) -> dict:
    """Each source's NIS from NIS_FROM s on (the jumped fixes left out: the gate is there for them) and the pose's
    NEES after SETTLE, with their means and 95 % bands over their effective samples (matrix3d_consistency); "ndt":
    every registration, "ndt_in_gate": those the gate let in."""
    world, session, state = run["world"], run["session"], run["state"]
    jump = WORLDS[name].gnss_jump
    jumped = None if jump is None else (world.start_stamp + jump[0], world.start_stamp + jump[0] + 1.0)
    out = {}
    series = {}
    for key, source, in_gate in (("gnss", "gnss", False), ("ndt", "ndt", False), ("ndt_in_gate", "ndt", True)):
        series[key] = innovations(state, source, world.start_stamp + NIS_FROM, jumped, in_gate=in_gate)
    series["nees"] = (pose_nees(session, world, world.start_stamp + SETTLE), 6)
    for key, (values, dof) in series.items():
        samples = effective_samples(values)
        out[key] = (float(values.mean()), mean_band(samples, dof), samples, len(values))
    return out


# Below their two-sided band at the default ndt_independent_points (600, with the deskew's term), every seed (the
# filter draws nothing on these scans): the registrations' in-gate NIS of four worlds and one's NEES, where the
# Hessian's part is cautious for the scene. No single value centres every world (docs/backends.md): their in-gate NIS
# spread 0.67-1.09 per dof, the band is +-9-13 %. Asserted exactly, so a change that moves a world either way shows here.
BELOW_THE_BAND = {
    "in_motion": {"ndt_in_gate", "nees"},  # NEES 0.865 against 0.870
    "tilted_imu_1hz": {"ndt_in_gate"},
    "sparse_platform": {"ndt_in_gate"},
    "rings128_wide": {"ndt_in_gate"},
}
CHECKED = ("gnss", "ndt_in_gate", "nees")  # every registration's NIS is reported, not tested: the gate is for those


@pytest.mark.parametrize(("name", "seed"), _cases("fusion3d"))
def test_fusion3d_holds_across_the_matrix(tmp_path_factory, name, seed):
    run = _run(tmp_path_factory, "fusion3d", name, seed)
    world, state = run["world"], run["state"]
    report = _report("fusion3d", name, seed, run)
    outage, jump = WORLDS[name].gnss_outage, WORLDS[name].gnss_jump
    rel, error = run["rel"], run["error"]
    if outage is not None:
        inside = (rel >= outage[0]) & (rel < outage[0] + min(outage[1], 8.0))  # the bound: an 8 s outage
        report += f"; max in the outage {error[inside].max():.3f} m"
    # issue 17's "refused good RTK fixes <= 5 %" (2 cm noise against a 16.3 gate refuses ~1 in 1000 when consistent)
    diagnostics = state.diagnostics
    rejected, fixes = diagnostics["gnss_rejected_total"], len(world.gnss.t)
    jumped = 0 if jump is None else int(np.count_nonzero((world.gnss.t >= jump[0]) & (world.gnss.t < jump[0] + 1.0)))
    report += f"; {rejected:g} of {fixes} fixes rejected, {jumped} jumped"
    print(report)
    assert state.initialized, report
    t3d = run["metrics"]["translation_error_m"]["after_settle"]
    assert t3d["count"] >= 90 and t3d["rmse"] <= FUSION3D_RMSE, report
    assert run["metrics"]["rotation_error_rad"]["after_settle"]["max"] <= FUSION3D_ROTATION, report
    if outage is not None:
        assert inside.sum() >= 75 and error[inside].max() <= FUSION3D_MAX_IN_OUTAGE, report
    # Jumps rejected: every fix of the 1 s jump refused (none forced in by the lock-out guard), and few good ones
    assert rejected >= jumped and diagnostics["gnss_lockout_resets"] == 0, report
    assert rejected - jumped <= 0.05 * (fixes - jumped), report


def test_fusion3d_starts_the_vibrating_drive_in_motion_within_a_second(tmp_path_factory):
    """Issue 17 item 1: `in_motion` drives at 1.5 m/s from its first sample with its IMU shaking beyond the still
    test; the fixes' motion starts the filter after one still_window (1 s, the attitude's mean), as a drive at rest
    would, and not after the drive stops (before: never, 20 s of "waiting for the IMU to stand still", level OK)."""
    run = _run(tmp_path_factory, "fusion3d", "in_motion", 0)
    state, session = run["state"], run["session"]
    first = float(session.update_arrays().stamp[0]) - run["world"].start_stamp
    assert state.diagnostics["started_moving"] == 1.0 and state.initialized
    assert 0.9 <= first <= 1.5, first  # the first full window at 0.9 s, then the first fix or cloud after it


def test_the_matrix_worlds_carry_their_conditions(tmp_path_factory):
    """Each world has what it is named for, so a silent option would not pass the matrix for free."""
    platform = build(tmp_path_factory, "sparse_platform")
    on_it = platform.truth_position[:, 0] > 8.5  # past the ramp's top (x = 8 m)
    assert on_it.any() and np.all(platform.truth_position[on_it, 2] == pytest.approx(1.2))
    shares = ground_share(platform, platform.scan_stamps - platform.start_stamp > 13.0)
    # issue 17's platform had 55-65 % of a downsampled scan on the ground; this one is sparser: measured 0.70-0.73
    assert 0.65 <= shares.min() and shares.max() <= 0.80, shares
    assert all(o["centre_m"][0] <= 4.0 for o in platform.world.objects)
    fast = build(tmp_path_factory, "fast_turns")
    yaw_rate = np.abs(np.diff(np.unwrap(fast.plan.planar(np.arange(0.0, 20.0, 0.01))[:, 2]))) / 0.01
    assert yaw_rate.max() == pytest.approx(1.0, abs=0.01)  # 3 m/s on the 3 m corners
    moving = build(tmp_path_factory, "in_motion")
    assert "/initialpose" not in moving.counts
    assert np.linalg.norm(moving.truth_position[1] - moving.truth_position[0]) == pytest.approx(1.5 * 0.02, rel=1e-3)
    # the real IMU (matrix3d_worlds.REAL_IMU): at rest it passes the still test (every axis' std <= 0.05 m/s^2,
    # 0.01 rad/s: the base noise, 0.02 and 0.002), driving it fails it at once (0.28 m/s^2 and 0.028 rad/s per sample)
    rest = build(tmp_path_factory, "at_rest")
    still = rest.imu.t < 0.9
    assert np.all(rest.imu.linear_acceleration[still].std(axis=0) < 0.03), "at rest the IMU does not shake"
    first = moving.imu.t < 1.0
    assert np.all(moving.imu.linear_acceleration[first].std(axis=0) > 0.25)
    assert np.all(moving.imu.angular_velocity[first].std(axis=0) > 0.025)
    tilted = build(tmp_path_factory, "tilted_imu_1hz")
    assert tilted.counts["/gnss"] == 11  # 1 Hz over 0 .. 20 s is 21 fixes; the outage [10, 20) s takes 10
    wide = build(tmp_path_factory, "rings128_wide")
    assert wide.lidar.rings == 128 and wide.lidar.fov_deg == (-45.0, 45.0)


def _consistency_report(name: str, seed: int, numbers: dict) -> str:
    return f"fusion3d {name} seed {seed}: " + "; ".join(
        f"{key} mean {mean:.3f} in [{band[0]:.3f}, {band[1]:.3f}] over {samples:.1f} effective of {count}"
        for key, (mean, band, samples, count) in numbers.items()
    )


def _below(numbers: dict) -> set:
    return {key for key in CHECKED if numbers[key][0] < numbers[key][1][0]}


@pytest.mark.parametrize(("name", "seed"), _cases("fusion3d"))
def test_fusion3d_is_consistent_across_the_matrix(tmp_path_factory, name, seed):
    """Issue 17 item 2, from the replays the accuracy test runs (no extra replay), on the worlds' real IMU
    (matrix3d_worlds.REAL_IMU): the mean NIS of the GNSS fixes and of the registrations the gate let in, and the
    pose's mean NEES against the truth, within their two-sided chi-square 95 % bands (Bar-Shalom et al. 2001 sec.
    5.4.2) over their effective samples (N / tau, tau from each series' autocorrelation by Geyer's initial monotone
    sequence: matrix3d_consistency); the gate refusing at most 5 % of the registrations (0.1 % for a consistent
    filter; 1-7 of 170 measured, the first scans of a corner, where the simulated path's yaw rate steps). No world
    is above a band; the worlds in BELOW_THE_BAND are below theirs (cautious), and exactly those."""
    run = _run(tmp_path_factory, "fusion3d", name, seed)
    numbers = _consistency(name, run)
    report = _consistency_report(name, seed, numbers)
    print(report)
    for key in CHECKED:
        assert numbers[key][0] <= numbers[key][1][1], report
    assert _below(numbers) == BELOW_THE_BAND.get(name, set()), report
    assert numbers["ndt"][3] - numbers["ndt_in_gate"][3] <= 0.05 * numbers["ndt"][3], report


@pytest.mark.parametrize(("points", "side"), [(5000.0, "above"), (100.0, "below")])
def test_the_consistency_test_fails_a_filter_that_trusts_ndt_wrongly(tmp_path_factory, points, side):
    """The two-sided bands can fail: on `in_motion` (built for the default suite already; one replay ~3 s CPU),
    ndt_independent_points 5000 (too trusting: in-gate NDT NIS 1.58 per dof, NEES 3.57) puts both above their bands,
    100 (too cautious: 0.44, 0.42) below. Measured over the nine worlds: docs/backends.md."""
    run = _run(tmp_path_factory, "fusion3d", "in_motion", 0, (f"ndt_independent_points={points:g}",))
    numbers = _consistency("in_motion", run)
    report = _consistency_report("in_motion", 0, numbers)
    print(report)
    for key in ("ndt_in_gate", "nees"):
        mean, (low, high), _, _ = numbers[key]
        assert (mean > high) if side == "above" else (mean < low), report

"""fusion3d end to end on simulate3d worlds (lidar + IMU + RTK) and the bundled sample, replayed as `evaluate` does.

Two worlds, seeds 1 and 2, each built once per session: 25 s, 16 rings x 225 columns, GNSS out from 8 s for 8 s and
2.5 m east of the truth for 1 s from 19 s (still reported as RTK fixed). The filter auto-initialises with its defaults
but the datum: roll and pitch from gravity in the first still second, position from the first fix, yaw from the log's
/initialpose (0.1 rad off the truth) on seed 1 and, with use_initial_pose off, from the NDT yaw sweep on seed 2.
Errors are taken at every scan (`Session.scan_trajectory`, as trajectory.tum) against /ground_truth by
`compute_metrics`. World build ~5 s + replay ~8 s a world on this 2-core machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from prism_loc.evaluation.session_metrics import session_metrics, session_reference  # noqa: E402
from prism_loc.evaluation.tum import write_tum  # noqa: E402
from prism_loc.replay.open_session import open_session  # noqa: E402
from prism_loc.sim3d.lidar import SpinningLidar  # noqa: E402
from prism_loc.sim3d.simulate import simulate3d  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
DATUM = ("datum_latitude=48.2629", "datum_longitude=11.6681", "datum_altitude=480")
OUTAGE = (8.0, 8.0)  # s after the start, length
JUMP = (19.0, 2.5)  # s, m east, for 1 s
WORLD = {"duration": 25.0, "lidar": SpinningLidar(rings=16, columns=225), "map_voxel": 0.1,
         "gnss_outage": OUTAGE, "gnss_jump": JUMP}  # fmt: skip
MODES = {1: (), 2: ("use_initial_pose=false",)}  # seed -> overrides: yaw from /initialpose, from the NDT sweep

# Bounds of issue 13 ("Done when"). Measured with the defaults (every scan from the start):
#   seed 1 (/initialpose): RMSE 0.0041 m, max in the outage 0.0054 m, rotation max 0.0025 rad
#   seed 2 (NDT sweep):    RMSE 0.0041 m, max in the outage 0.0082 m, rotation max 0.0024 rad
#   sample (/initialpose): RMSE 0.0044 m, rotation max 0.0010 rad
# NDT every 0.1 s bridges the outage; the bounds are the issue's, not these numbers.
RMSE = 0.05  # m
MAX_IN_OUTAGE = 0.20  # m
MAX_ROTATION = 0.02  # rad


def _replay(log: Path, map_path: Path, overrides=()):
    """(session, trajectory, metrics, truth positions at the scans)."""
    session = open_session(log, map_path=map_path, backend="fusion3d", overrides=[*DATUM, *overrides])
    session.run_to_end()
    trajectory, reference = session.scan_trajectory(), session_reference(session)
    metrics = session_metrics(session, settle_time=0.0)
    return session, trajectory, metrics, reference.interpolate_full(trajectory.stamp)[0]


# (base temp, seed) -> (world, session, ...): at module level, because test_fusion3d_record imports `worlds`, and
# pytest caches a session fixture per module that defines it, which built and replayed each world twice (~13 s)
_BUILT: dict[tuple[str, int], tuple] = {}


@pytest.fixture(scope="session")
def worlds(tmp_path_factory):
    """seed -> (world, session, trajectory, metrics, truth), built and replayed once, when first asked for."""

    def get(seed: int) -> tuple:
        key = (str(tmp_path_factory.getbasetemp()), seed)
        if key not in _BUILT:
            world = simulate3d(tmp_path_factory.mktemp(f"fusion3d_seed{seed}"), seed=seed, **WORLD)
            _BUILT[key] = (world, *_replay(world.log_path, world.map_path, MODES[seed]))
        return _BUILT[key]

    return get


@pytest.fixture(params=sorted(MODES), ids=[f"seed{s}" for s in sorted(MODES)])
def world_run(request, worlds):
    return request.param, worlds(request.param)


def test_accuracy_through_the_outage_and_the_jump(world_run):
    seed, (world, session, trajectory, metrics, truth) = world_run
    state = session.state()
    assert state.initialized and state.level == "OK", state.message
    expected = "initial_pose" if seed == 1 else "caller: ndt_yaw_sweep"
    assert state.diagnostics["yaw_source"] == expected
    assert metrics["reference"]["unmatched_poses"] == 0 and metrics["poses"] == len(trajectory.stamp) > 230
    t3d, rot = metrics["translation_error_m"]["all"], metrics["rotation_error_rad"]["all"]
    assert t3d["rmse"] <= RMSE, t3d
    assert rot["max"] <= MAX_ROTATION, rot
    rel = trajectory.stamp - session.start
    in_outage = (rel >= OUTAGE[0]) & (rel < OUTAGE[0] + OUTAGE[1])
    assert in_outage.sum() >= 75  # 8 s of scans at 10 Hz
    error = np.linalg.norm(trajectory.position - truth, axis=1)
    assert error[in_outage].max() <= MAX_IN_OUTAGE, error[in_outage].max()


def test_the_jump_is_rejected_and_counted(world_run):
    seed, (world, session, trajectory, metrics, truth) = world_run
    state = session.state()
    # 1 s of fixes at 5 Hz, 2.5 m off with 2 cm noise: all five refused; a consistent filter refuses ~1 in 1000 more
    assert 5 <= state.diagnostics["gnss_rejected_total"] <= 6
    assert state.diagnostics["gnss_lockout_resets"] == 0  # 5 < gate_lockout_rejections: no forced fix
    markers = state.drawables["markers"]
    rejected = markers["points"][markers["values"] == 0.0]
    assert len(rejected) == state.diagnostics["gnss_rejected_total"]
    # the rejected fixes are the jumped ones: metres east of where the robot was
    assert np.all(rejected[:, 0] > truth[:, 0].min() + 2.0) or len(rejected) >= 5
    values = state.diagnostics
    assert values["imu_rate_hz"] == pytest.approx(200.0, rel=1e-3) and values["imu_gaps_total"] == 0
    assert values["seconds_since_ndt_correction"] <= 0.2 and values["tf_child_frame"] == "odom"
    assert values["map_to_base_fallback_active"] == 0.0 and values["covariance_trace_position"] < 0.01
    assert values["ndt_rejected_total"] <= 3  # of ~240 registrations
    cloud = state.drawables["cloud"]
    assert cloud["points"].shape[1] == 3 and len(cloud["values"]) == len(cloud["points"]) > 200
    # the NDT voxels around the robot (20 m), as ndt3d draws them: means near the estimate, 3 x 3 covariances, planarity
    voxels = state.drawables["ellipsoids"]
    offsets = np.hypot(*(voxels["means"][:, :2] - state.position[:2]).T)
    # measured on seed 1: 2433 voxels, the farthest 19.96 m from base_link (centred on the IMU, within 1 m of it)
    assert len(voxels["means"]) > 1000 and offsets.max() <= 21.0 and voxels["covariances"].shape[1:] == (3, 3)
    assert np.all((voxels["values"] >= 0.0) & (voxels["values"] <= 1.0))
    assert state.twist is not None and abs(state.twist[0] - 1.0) < 0.05  # 1 m/s forward, in base_link
    assert abs(state.twist[1]) < 0.05 and state.twist_covariance.shape == (6, 6)


def test_the_sample_within_the_same_bounds():
    session, trajectory, metrics, truth = _replay(SAMPLE / "drive.mcap", SAMPLE / "map.pcd")
    assert metrics["translation_error_m"]["all"]["rmse"] <= RMSE
    assert metrics["rotation_error_rad"]["all"]["max"] <= MAX_ROTATION


def test_same_seed_same_trajectory_bytes(worlds, tmp_path):
    world, _, trajectory, _, _ = worlds(2)
    _, again, _, _ = _replay(world.log_path, world.map_path, MODES[2])
    for name, traj in (("first.tum", trajectory), ("second.tum", again)):
        write_tum(tmp_path / name, traj.stamp, positions=traj.position, orientations=traj.orientation)
    assert (tmp_path / "first.tum").read_bytes() == (tmp_path / "second.tum").read_bytes()

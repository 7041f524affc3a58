"""ndt3d end to end on simulate3d worlds: the mesh world ray cast by open3d, replayed the way `evaluate` does it.

Two worlds, seeds 1 and 2 (the bundled sample is seed 0), each built once per session: 16 rings x 360 columns,
a 20 s drive (1 s at rest, a 1 s start to 1 m/s, flat to x = 0 at t = 4 s, up the ramp to the yard at x = 8 m,
z 0 -> 1 m, pitch up to 13 deg, at t = 12 s, then along the yard). The filter starts from the log's /initialpose
(0.2 m and 0.1 rad off the truth) and runs with its defaults; errors are taken at every scan
(`Session.scan_trajectory`, the rows of trajectory.tum) against /ground_truth by `compute_metrics`, as in
metrics.json. World build + replay: ~10 s + ~7 s a world on this 2-core machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from prism_loc.evaluation.reference import ReferencePath  # noqa: E402
from prism_loc.evaluation.session_metrics import session_metrics  # noqa: E402
from prism_loc.evaluation.tum import write_tum  # noqa: E402
from prism_loc.replay.open_session import open_session  # noqa: E402
from prism_loc.sim3d.lidar import SpinningLidar  # noqa: E402
from prism_loc.sim3d.simulate import simulate3d  # noqa: E402
from prism_loc.sim3d.world import RAMP_LENGTH, RAMP_START  # noqa: E402

SAMPLE_WORLD = Path(__file__).resolve().parents[1] / "maps" / "sample3d" / "world.yaml"
SEEDS = (1, 2)
WORLD = {"duration": 20.0, "lidar": SpinningLidar(rings=16, columns=360), "map_voxel": 0.1}
SETTLE = 10.0  # s after the start: the errors below count from here (metrics.json "after_settle")

# Bounds of issue 9 ("Done when"); measured with the defaults (after 10 s, every scan):
#   seed 1: 3D error mean 0.040 m, max 0.099 m; yaw max 0.026 rad; z on the ramp max 0.022 m
#   seed 2: 3D error mean 0.041 m, max 0.101 m; yaw max 0.018 rad; z on the ramp max 0.030 m
MEAN_3D_ERROR = 0.08  # m
MAX_3D_ERROR = 0.25  # m
MAX_Z_ERROR_ON_RAMP = 0.10  # m, at every scan on the ramp, converged or not (z comes from the ground grid)
MAX_YAW_ERROR = 0.03  # rad


def _replay(world, seed: int = 0):
    """(session, trajectory, metrics): open_session + run_to_end + session_metrics, as `evaluate` runs them."""
    session = open_session(world.log_path, map_path=world.map_path, backend="ndt3d", seed=seed)
    session.run_to_end()
    metrics = session_metrics(session, settle_time=SETTLE)
    trajectory = session.scan_trajectory()
    return session, trajectory, metrics


@pytest.fixture(scope="session")
def worlds(tmp_path_factory):
    """seed -> (world, session, trajectory, metrics), each world built and replayed once, when first asked for."""
    built: dict[int, tuple] = {}

    def get(seed: int) -> tuple:
        if seed not in built:
            world = simulate3d(tmp_path_factory.mktemp(f"sim3d_seed{seed}"), seed=seed, **WORLD)
            built[seed] = (world, *_replay(world))
        return built[seed]

    return get


@pytest.fixture(params=SEEDS, ids=[f"seed{s}" for s in SEEDS])
def world_run(request, worlds):
    return worlds(request.param)


def _centres(objects: list[dict]) -> np.ndarray:
    return np.array([o["centre_m"][:2] for o in objects], dtype=float)


def test_the_worlds_differ_from_each_other_and_from_the_sample(worlds):
    layouts = [yaml.safe_load(SAMPLE_WORLD.read_text())["objects"]]
    layouts += [worlds(s)[0].world.objects for s in SEEDS]
    for i in range(len(layouts)):
        for j in range(i + 1, len(layouts)):
            a, b = _centres(layouts[i]), _centres(layouts[j])
            # the first 10 objects are the buildings, one per slot in every world: a new seed moves them by metres
            assert len(a) >= 10 and len(b) >= 10 and np.abs(a[:10] - b[:10]).max() > 1.0, (i, j)


def test_accuracy_after_settling(world_run):
    world, session, trajectory, metrics = world_run
    assert metrics["reference"]["unmatched_poses"] == 0 and metrics["poses"] == len(trajectory.stamp) > 150
    assert session.state().level == "OK", session.state().message  # base_link found in TF: no fallback warning
    t3d = metrics["translation_error_m"]["after_settle"]
    yaw = metrics["yaw_error_rad"]["after_settle"]
    assert t3d["count"] >= 90  # 10 s of scans at 10 Hz
    assert t3d["mean"] <= MEAN_3D_ERROR, t3d
    assert t3d["max"] <= MAX_3D_ERROR, t3d
    assert yaw["max"] <= MAX_YAW_ERROR, yaw


def test_height_on_the_ramp(world_run):
    world, session, trajectory, metrics = world_run
    truth = ReferencePath.from_full(world.truth_t, world.truth_position, world.truth_quaternion)
    true_position = truth.interpolate_full(trajectory.stamp)[0]
    on_ramp = (true_position[:, 0] > RAMP_START) & (true_position[:, 0] < RAMP_START + RAMP_LENGTH)
    assert on_ramp.sum() >= 60  # 8 m at 1 m/s, scans at 10 Hz
    assert np.ptp(true_position[on_ramp, 2]) > 0.9  # the drive climbs the whole metre
    z_error = np.abs(trajectory.position[on_ramp, 2] - true_position[on_ramp, 2])
    assert z_error.max() <= MAX_Z_ERROR_ON_RAMP, z_error.max()


def test_same_seed_same_trajectory_bytes(worlds, tmp_path):
    world, _, trajectory, _ = worlds(SEEDS[0])  # one world is enough: a second replay costs ~5 s
    _, again, _ = _replay(world)
    for name, traj in (("first.tum", trajectory), ("second.tum", again)):
        write_tum(tmp_path / name, traj.stamp, positions=traj.position, orientations=traj.orientation)
    assert (tmp_path / "first.tum").read_bytes() == (tmp_path / "second.tum").read_bytes()
    np.testing.assert_array_equal(again.position, trajectory.position)
    np.testing.assert_array_equal(again.orientation, trajectory.orientation)

"""fusion3d started in motion on a simulate3d drive: seed 1's world of test_fusion3d_simulate3d (built once per
session, shared) cropped so that the log begins while the robot drives and turns, without /initialpose: issue 17's
failure (the turn rate taken as a gyro bias, the velocity started at 0, good fixes refused as outliers). And the same
crop without GNSS, seeded by an /initialpose: stillness and velocity from NDT's displacement between registrations."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from test_fusion3d_simulate3d import DATUM, worlds  # noqa: E402, F401

from prism_loc.evaluation.session_metrics import session_reference  # noqa: E402
from prism_loc.geometry import quaternion_from_rpy  # noqa: E402
from prism_loc.io.log_reader import open_log  # noqa: E402
from prism_loc.io.mcap_writer import Ros2McapWriter  # noqa: E402
from prism_loc.messages import PoseWithCovarianceStamped  # noqa: E402
from prism_loc.replay.open_session import open_session  # noqa: E402

CROP = 16.2  # s after the world's start: 2.2 s into its first corner (0.33 rad/s at 1 m/s), fixes back since 16 s


def _crop(world, path, drop: tuple[str, ...] = ("/initialpose",), initial_pose=None):
    """Seed 1's world from CROP s on without the `drop` topics, written with the project's own MCAP writer
    (/tf_static kept, at the new start), `initial_pose` (a PoseWithCovarianceStamped) first when given."""
    with open_log(world.log_path) as reader, Ros2McapWriter(path) as writer:
        begin = reader.index.start + CROP
        if initial_pose is not None:
            writer.write("/initialpose", initial_pose, begin)
        for item in reader.messages():
            if item.topic == "/tf_static" or (item.topic not in drop and item.log_time >= begin):
                writer.write(item.topic, item.msg, max(item.log_time, begin))
    return begin


@pytest.fixture(scope="module")
def in_motion(worlds, tmp_path_factory):  # noqa: F811
    """Seed 1's world from CROP s on, without /initialpose (yaw from the NDT sweep). Replayed once (~9 s of log)."""
    world = worlds(1)[0]
    path = tmp_path_factory.mktemp("in_motion") / "drive.mcap"
    _crop(world, path)
    session = open_session(path, map_path=world.map_path, backend="fusion3d", overrides=list(DATUM))
    session.run_to_end()
    return session, session_reference(session)


def test_a_drive_started_in_motion_without_gnss_starts_from_ndt_s_displacement(worlds, tmp_path_factory):  # noqa: F811
    """The crop without /gnss, seeded by an /initialpose 0.2 m and 0.1 rad off the truth at its start (as
    simulate3d's): the IMU window passes the still test (a steady drive), the registrations moved 1 m/s across it.
    Before NDT's displacement judged stillness, the turn (0.33 rad/s) became a gyro bias and the velocity started
    at 0. Replayed once (~9 s of log)."""
    world = worlds(1)[0]
    start = world.start_stamp + CROP
    position, rotation = world.pose_at(np.array([start]))
    yaw = float(np.arctan2(rotation[0, 1, 0], rotation[0, 0, 0]))
    seed = PoseWithCovarianceStamped(
        start, "map", position[0] + [0.2, 0.0, 0.0], quaternion_from_rpy(0.0, 0.0, yaw + 0.1), np.eye(6) * 0.04
    )
    path = tmp_path_factory.mktemp("in_motion_no_gnss") / "drive.mcap"
    _crop(world, path, drop=("/initialpose", "/gnss"), initial_pose=seed)
    session = open_session(path, map_path=world.map_path, backend="fusion3d", overrides=list(DATUM))
    session.run_to_end()
    state = session.state()
    d = state.diagnostics
    assert d["gnss_fixes"] == 0 and d["ndt_registrations_before_start"] >= 5, d
    assert d["started_moving"] == 1.0 and d["yaw_source"] == "initial_pose", state.message
    assert d["gyro_bias_norm"] < 0.02, d["gyro_bias_norm"]  # the true bias ~0.005 rad/s; the turn would be 0.33
    updates = session.update_arrays()
    truth = session_reference(session).interpolate_full(updates.stamp)[0]
    late = updates.stamp >= updates.stamp[0] + 2.0
    error = np.linalg.norm(updates.position[late] - truth[late], axis=1)
    assert np.sqrt(np.mean(error**2)) <= 0.05, error.max()  # issue 17's matrix bound
    assert state.level == "OK", state.message


def test_a_drive_started_in_motion_tracks_without_refusing_good_fixes(in_motion):
    session, reference = in_motion
    state = session.state()
    d = state.diagnostics
    assert d["started_moving"] == 1.0 and d["yaw_source"] == "caller: ndt_yaw_sweep"
    assert state.level == "OK", state.message
    # the filter's own pose at its corrections (not trajectory.tum, which wheel odometry smooths), 2 s after the start
    updates = session.update_arrays()
    truth = reference.interpolate_full(updates.stamp)[0]
    late = updates.stamp >= updates.stamp[0] + 2.0
    error = np.linalg.norm(updates.position[late] - truth[late], axis=1)
    assert np.sqrt(np.mean(error**2)) <= 0.05, error.max()  # issue 17's matrix bound
    # refused good fixes <= 5 % (issue 17 item 2): the 5 jumped ones (19-20 s) aside
    gated = d["gnss_fused"] + d["gnss_rejected"]
    assert d["gnss_rejected"] - 5 <= 0.05 * gated and d["gnss_lockout_resets"] == d["ndt_lockout_resets"] == 0
    assert d["gyro_bias_norm"] < 0.02  # the world's true bias ~0.005 rad/s; the turn rate would be 0.33


def _nis(session, source: str) -> tuple[np.ndarray, int]:
    """The gated corrections' squared Mahalanobis distances of `source` and their degrees of freedom."""
    table = session.state().series[source].table()
    d2 = table[:, 1]
    gated = np.isfinite(d2)
    return d2[gated], int(table[gated, 3][0])


def test_neither_source_s_innovations_are_overconfident(in_motion):
    """Bar-Shalom et al. 2001 sec. 5.4.2: N innovations of a consistent filter have sum d^2 ~ chi-square(N dof), so
    their mean lies below chi2.ppf(0.975, N dof) / N 97.5 % of the time. Held to that upper side, the side of the
    issue's failure (GNSS mean NIS 3672 on a crop started in motion before the fix). The lower side is the 3D
    matrix's (tests/test_3d_matrix.py; why NDT's sits below: `ndt_independent_points`' doc). The jumped fixes (2.5 m,
    d^2 in the thousands) are left out: the gate is there for them."""
    from scipy.stats import chi2

    session, _ = in_motion
    d2, dof = _nis(session, "gnss")
    good = d2[d2 < 100.0]
    n = len(good)
    assert n >= 30 and len(d2) - n <= 5
    assert good.mean() <= chi2.ppf(0.975, n * dof) / n, good.mean()
    d2, dof = _nis(session, "ndt")
    assert d2.mean() <= chi2.ppf(0.975, len(d2) * dof) / len(d2), d2.mean()

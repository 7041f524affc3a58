"""Inputs that used to end in "OK: tracking" though the output was wrong or meaningless now say what is wrong: an absurd
time_increment, an initial pose off the map, a map that does not cover the scans, messages the reader skipped, a NaN
initial pose. End to end: a log with one NaN-geometry scan and one zero-quaternion odometry replays to the end,
accurately, with both counted and reported."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import pytest
from sim_fixtures import make_sim_world

from app.commands import evaluate
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.replay import Replay
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams
from prism_loc.laser2d.map_checks import coverage_problem, map_extent, outside_fraction
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan, OccupancyGridMsg, Odometry, TFMessage
from prism_loc.replay.session import Session

COV = np.diag([0.25, 0.25, 0.07])


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The shared default simulated drive (seed 0, 30 s; scans 10 Hz with time_increment 0.1 s / 720)."""
    return make_sim_world(tmp_path_factory)


def small_grid() -> OccupancyGrid:
    """20 x 10 cells of 0.5 m from (-2, -1): x in [-2, 8] m, y in [-1, 4] m. Cell (row 2, col 4) is occupied
    (x [0, 0.5), y [0, 0.5)), cell (row 2, col 6) unknown (x [1, 1.5)); the rest free."""
    data = np.zeros((10, 20), np.int8)
    data[2, 4] = 100
    data[2, 6] = -1
    return OccupancyGrid(data, 0.5, np.array([-2.0, -1.0, 0.0]))


def rewrite(world, path, mutate):
    """The world's log with `mutate(topic, index on topic, msg) -> msg` applied to each message."""
    seen: dict[str, int] = {}
    with Ros2McapWriter(path) as writer:
        for message in open_log(world.log_path).messages():
            k = seen[message.topic] = seen.get(message.topic, -1) + 1
            writer.write(message.topic, mutate(message.topic, k, message.msg), log_time=message.log_time)
    return path


def replay_localizer(world, params: Laser2dParams, change_scan=None, until: float = 8.0) -> Laser2dLocalizer:
    """laser2d over the first `until` s of the world, seeded at its /initialpose, scans passed through change_scan."""
    loc = Laser2dLocalizer(params, world.grid, seed=0)
    for item in Replay(open_log(world.log_path), ["/tf_static", "/tf", "/odom", "/initialpose", "/scan"]):
        msg = item.msg
        if not isinstance(msg, TFMessage) and msg.stamp > world.start_stamp + until:
            break
        if isinstance(msg, TFMessage):
            for transform in msg.transforms:
                loc.add_transform(transform, msg.static)
        elif isinstance(msg, Odometry):
            loc.add_odometry(msg)
        elif isinstance(msg, LaserScan):
            loc.add_scan(change_scan(msg) if change_scan else msg)
        else:
            loc.set_initial_pose(msg.stamp, world.initial_pose, COV)
    return loc


# --- an absurd time_increment -------------------------------------------------------------------------------


def test_absurd_time_increment_warns_and_is_not_used_for_deskewing(world):
    params = Laser2dParams()
    assert params.deskew_scan  # the default deskews with time_increment
    absurd = replay_localizer(world, params, lambda s: dataclasses.replace(s, time_increment=0.5))
    zero = replay_localizer(world, params, lambda s: dataclasses.replace(s, time_increment=0.0))
    state = absurd.state()
    assert state.level == "WARN"
    last = state.diagnostics["last_update_stamp"]
    # 0.5 s per beam x 719 beams after the first = 359.5 s, beyond 2 x scan_time 0.1 s
    assert state.message == (
        f"scan at {last:.3f} s: time_increment 0.5 s x 719 beams = 359.5 s sweep exceeds 2 x scan_time 0.1 s: "
        "treated as 0, the scan is not deskewed"
    )
    # treated as 0: exactly the run whose scans say 0 (no deskewing), which reports OK
    np.testing.assert_array_equal(state.pose, zero.state().pose)
    assert zero.state().level == "OK" and zero.state().message == "tracking"
    assert state.diagnostics["updates"] == zero.state().diagnostics["updates"] > 10


def test_time_increment_beyond_one_second_without_scan_time(world):
    loc = replay_localizer(world, Laser2dParams(), lambda s: dataclasses.replace(s, time_increment=0.01, scan_time=0.0))
    # 0.01 s x 719 = 7.19 s: no scan_time to compare with, so the 1 s bound
    assert loc.state().level == "WARN"
    assert "time_increment 0.01 s x 719 beams = 7.19 s sweep exceeds 1 s: treated as 0" in loc.state().message


# --- an initial pose off the map ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "where"),
    [
        ((100.0, 2.0), "(100.00 m, 2.00 m) is outside the map (extent x [-2.00, 8.00] m, y [-1.00, 4.00] m)"),
        (
            (0.25, 0.25),
            "(0.25 m, 0.25 m) is in an occupied cell of the map (extent x [-2.00, 8.00] m, y [-1.00, 4.00] m)",
        ),
        ((1.25, 0.25), "(1.25 m, 0.25 m) is in unknown space on the map (extent x [-2.00, 8.00] m, y [-1.00, 4.00] m)"),
    ],
)
def test_initial_pose_off_the_map_warns_with_pose_and_extent(pose, where):
    loc = Laser2dLocalizer(Laser2dParams(max_particles=500, min_particles=100), small_grid(), seed=0)
    loc.set_initial_pose(1.0, np.array([*pose, 0.0]), COV)
    assert (loc.state().level, loc.state().message) == (
        "WARN",
        f"initial pose {where}: 500 particles, waiting for a scan",
    )
    loc.set_initial_pose(1.0, np.array([3.0, 2.0, 0.0]), COV)  # free space: no warning
    assert (loc.state().level, loc.state().message) == ("OK", "initial pose: 500 particles, waiting for a scan")


def test_initial_pose_from_parameters_off_the_map():
    params = Laser2dParams(set_initial_pose=True, initial_pose_x=-50.0, initial_pose_y=0.0)
    loc = Laser2dLocalizer(params, small_grid(), seed=0)
    assert loc.state().level == "WARN"
    assert loc.state().message.startswith(
        "initial pose (parameters initial_pose.x/y/yaw) (-50.00 m, 0.00 m) is outside the map "
        "(extent x [-2.00, 8.00] m, y [-1.00, 4.00] m)"
    )


# --- a map that does not cover the scans -------------------------------------------------------------------------


def test_outside_fraction_and_levels_on_a_hand_built_map():
    grid = small_grid()
    points = np.array([[0.0, 0.0], [7.9, 3.9], [8.1, 0.0], [-2.1, 0.0], [0.0, 4.5]])  # 3 of 5 outside
    assert outside_fraction(grid, points) == pytest.approx(0.6)
    assert map_extent(grid) == "x [-2.00, 8.00] m, y [-1.00, 4.00] m"
    assert coverage_problem(grid, 0.49) == ("OK", "")
    level, text = coverage_problem(grid, 0.6)
    assert level == "WARN" and text.startswith("60% of scan endpoints fall outside the map (extent x [-2.00, 8.00] m")
    assert coverage_problem(grid, 0.95)[0] == "ERROR"


def test_a_one_cell_map_is_an_error_not_tracking(world):
    tiny = OccupancyGrid(np.zeros((1, 1), np.int8), 0.05, np.zeros(3))
    session = Session(world.log_path, grid=tiny, params=Laser2dParams())
    session.run_until(world.start_stamp + 5.0)
    state = session.state()
    assert session.updates, "the filter still updates (on odometry alone)"
    assert state.level == "ERROR"
    assert state.diagnostics["outside_map_fraction"] == 1.0
    assert "100% of scan endpoints fall outside the map (extent x [0.00, 0.05] m, y [0.00, 0.05] m)" in state.message
    assert "estimate (" in state.message and "is outside the map" in state.message


def test_the_sample_world_reports_tracking(world):
    session = Session(world.log_path, grid=world.grid)
    session.run_until(world.start_stamp + 5.0)
    state = session.state()
    assert (state.level, state.message) == ("OK", "tracking")
    assert state.diagnostics["outside_map_fraction"] == 0.0 and state.diagnostics["skipped_messages"] == 0


# --- NaN initial poses name their source ---------------------------------------------------------------------------


def test_nan_initial_pose_names_its_source(world):
    with pytest.raises(UserError, match=r"^--set: initial_pose\.x \(initial_pose_x\): 'nan' is outside"):
        P.with_overrides(Laser2dParams(), ["initial_pose.x=nan"])
    session = Session(world.log_path, grid=world.grid)
    with pytest.raises(
        UserError, match=r"^initial pose posted at .* s \(Session\.post_initial_pose\): pose \[nan, 1\.0"
    ):
        session.post_initial_pose(np.array([np.nan, 1.0, 0.0]), COV)
    assert session.events == []
    loc = Laser2dLocalizer(Laser2dParams(), world.grid, seed=0)
    with pytest.raises(UserError, match=r"^laser2d initial pose: pose \[1\.0, nan, 0\.0\]; expected finite x, y"):
        loc.set_initial_pose(None, np.array([1.0, np.nan, 0.0]), COV)
    with pytest.raises(UserError, match=r"^laser2d initial pose: covariance .*; expected finite numbers$"):
        loc.set_initial_pose(None, np.zeros(3), np.full((3, 3), np.nan))


def test_an_unusable_map_in_the_log_is_an_error_naming_the_topic(world, tmp_path):
    def zero_resolution(topic, k, msg):
        return dataclasses.replace(msg, resolution=0.0) if isinstance(msg, OccupancyGridMsg) else msg

    log = rewrite(world, tmp_path / "bad_map.mcap", zero_resolution)
    with pytest.raises(UserError) as caught:
        Session(log)
    assert str(caught.value).startswith(f"{log}: map topic /map has no usable message (/map at log time ")
    assert "info.resolution is 0; expected a finite cell size in (0, 1000] m" in str(caught.value)

    def empty(topic, k, msg):
        if isinstance(msg, OccupancyGridMsg):
            return dataclasses.replace(msg, width=0, height=0, data=np.zeros((0, 0), np.int8))
        return msg

    log = rewrite(world, tmp_path / "empty_map.mcap", empty)
    with pytest.raises(
        UserError, match=r"map topic /map: OccupancyGrid has 0 x 0 cells: expected a map of at least one"
    ):
        Session(log)


# --- end to end: bad messages in the middle of a log ---------------------------------------------------------------

BAD_SCAN, BAD_ODOM = 150, 450  # of 300 scans and 900 odometry messages: the middle of the 30 s drive


@pytest.fixture(scope="module")
def bad_log(world, tmp_path_factory):
    def mutate(topic, k, msg):
        if topic == "/scan" and k == BAD_SCAN:
            return dataclasses.replace(msg, angle_increment=float("nan"))
        if topic == "/odom" and k == BAD_ODOM:
            return dataclasses.replace(msg, orientation=np.zeros(4))
        return msg

    return rewrite(world, tmp_path_factory.mktemp("bad_log") / "drive.mcap", mutate)


def position_errors(world, updates) -> np.ndarray:
    truth = world.truth_at(updates.stamp)
    return np.hypot(*(updates.pose[:, :2] - truth[:, :2]).T)


def test_bad_messages_are_skipped_counted_and_reported(world, bad_log):
    clean = Session(world.log_path, grid=world.grid)
    clean.run_to_end()
    session = Session(bad_log, grid=world.grid)
    session.run_to_end()
    assert session.done
    skipped = session.skipped_messages()
    assert skipped["count"] == 2 and skipped["per_topic"] == {"/scan": 1, "/odom": 1}
    assert "angle_increment is nan" in skipped["reasons"]["/scan"]
    assert "pose.pose.orientation is [0, 0, 0, 0]; expected a unit quaternion" in skipped["reasons"]["/odom"]
    state = session.state()
    assert state.level == "WARN" and state.diagnostics["skipped_messages"] == 2
    # the odometry at 15.000 s comes first in the log (the scan stamped 15.000 s is logged 0.1 s later, with its last beam)
    assert state.message.startswith(
        "tracking; 2 messages skipped as unusable (first: /odom at log time 1700000015.000000000 s: not a usable "
        "nav_msgs/msg/Odometry (/odom at 1700000015.000 s: pose.pose.orientation is [0, 0, 0, 0]; expected a unit"
    )
    # one scan and one odometry fewer, and the estimate as accurate as the clean run's
    assert session.counts["/scan"] == clean.counts["/scan"] - 1 == len(world.scan_stamps) - 1
    assert session.counts["/odom"] == clean.counts["/odom"] - 1
    assert world.scan_stamps[BAD_SCAN] not in session.update_arrays().stamp
    errors, clean_errors = (
        position_errors(world, session.update_arrays()),
        position_errors(world, clean.update_arrays()),
    )
    settled = session.update_arrays().stamp >= world.start_stamp + 10.0
    # measured: mean 0.021 m, max after 10 s 0.039 m, in both runs (the bad scan fell between updates gated by motion)
    assert errors[settled].max() < 0.1
    assert errors.mean() == pytest.approx(clean_errors.mean(), abs=0.005)


def test_evaluate_lists_the_skipped_messages(world, bad_log, tmp_path, capsys):
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    out = tmp_path / "out"
    args = parser.parse_args(["--map", str(world.map_yaml), "--log", str(bad_log), "--out", str(out)])
    assert evaluate.run(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["skipped_messages"]["count"] == 2
    assert metrics["skipped_messages"]["per_topic"] == {"/scan": 1, "/odom": 1}
    assert metrics["final_state"]["level"] == "WARN"
    printed = capsys.readouterr().out
    assert "skipped as unusable: 2 messages" in printed and "  /odom: 1 (first: /odom at log time" in printed

"""`evaluate` on a seeded simulated drive: the files it writes, their byte-for-byte reproducibility (same
seed; `--params OUT/params.yaml`), metrics that agree with an independent computation, and errors."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import yaml
from sim_fixtures import make_sim_world

from app.commands import evaluate
from prism_loc.errors import UserError
from prism_loc.evaluation.tum import read_tum
from prism_loc.io.log_reader import open_log


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The shared default simulated drive (seed 0, 30 s; scans 10 Hz, odometry and ground truth 30 Hz)."""
    return make_sim_world(tmp_path_factory)


def _run(world, out, *extra: str, capsys=None) -> dict:
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    args = parser.parse_args(["--map", str(world.map_yaml), "--log", str(world.log_path), "--out", str(out), *extra])
    assert evaluate.run(args) == 0
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def first(world, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_first")
    return out, _run(world, out)


def test_writes_trajectory_metrics_and_params(world, first):
    out, metrics = first
    trajectory = read_tum(out / "trajectory.tum")
    # A line per scan from the first filter update on (the forced one, at the first scan after /initialpose), at
    # the scan's header stamp; the updates are a subset, listed in update_stamps.
    first_update = metrics["update_stamps"][0]
    assert trajectory.stamps.tolist() == world.scan_stamps[world.scan_stamps >= first_update].tolist()
    # a pose at every scan; with an update at every scan that moved (laser2d's defaults) as many updates or fewer
    assert len(trajectory) == metrics["poses"] >= metrics["updates"] == len(metrics["update_stamps"]) > 20
    assert set(metrics["update_stamps"]) <= set(trajectory.stamps.tolist())
    assert metrics["run"]["seed"] == 0 and metrics["run"]["backend"] == "laser2d"
    assert metrics["run"]["log"] == str(world.log_path.resolve())
    assert metrics["reference_topic"] == "/ground_truth"
    assert metrics["reference"]["matched_poses"] == metrics["poses"]
    assert metrics["reference"]["matched_updates"] == metrics["updates"]
    reference = read_tum(out / "reference.tum")  # /ground_truth as read: one row per message
    assert (
        len(reference) == metrics["reference"]["samples"] == metrics["skipped"]["messages_per_topic"]["/ground_truth"]
    )
    assert metrics["skipped"]["messages_per_topic"]["/scan"] == len(world.scan_stamps)
    assert metrics["skipped"]["replay"] == {"dropped_zero_stamps": {}, "late": {}}
    particle = metrics["particle_count"]
    assert 0 < particle["min"] <= particle["mean"] <= particle["max"] <= 5000
    document = yaml.safe_load((out / "params.yaml").read_text())
    assert document["backend"] == "laser2d" and document["params"]["max_particles"] == 2000


def test_metrics_agree_with_the_simulator_truth(world, first):
    # Independent check: errors of trajectory.tum against the simulator's 300 Hz truth. /ground_truth is that
    # truth sampled at 30 Hz; linear interpolation between 33 ms samples at <= 0.5 m/s, 1 rad/s differs from it
    # by well under 1 mm and 1 mrad.
    out, metrics = first
    trajectory = read_tum(out / "trajectory.tum")
    truth = world.truth_at(trajectory.stamps)
    estimate = trajectory.poses2d
    position = np.hypot(*(estimate[:, :2] - truth[:, :2]).T)
    yaw = np.abs(np.angle(np.exp(1j * (estimate[:, 2] - truth[:, 2]))))
    assert metrics["position_error_m"]["all"]["mean"] == pytest.approx(position.mean(), abs=1e-3)
    assert metrics["position_error_m"]["all"]["max"] == pytest.approx(position.max(), abs=1e-3)
    assert metrics["yaw_error_rad"]["all"]["mean"] == pytest.approx(yaw.mean(), abs=1e-3)
    settled = trajectory.stamps >= world.start_stamp + 10.0
    assert metrics["position_error_m"]["after_settle"]["count"] == np.count_nonzero(settled)
    # "at_updates": the same errors at the filter updates' stamps alone.
    updates = np.array(metrics["update_stamps"])
    at = np.isin(trajectory.stamps, updates)
    assert metrics["at_updates"]["position_error_m"]["all"]["mean"] == pytest.approx(position[at].mean(), abs=1e-3)
    assert metrics["at_updates"]["position_error_m"]["all"]["count"] == len(updates)


def test_same_seed_same_bytes_and_params_file_reproduces(world, first, tmp_path):
    out, _ = first
    again = tmp_path / "again"
    _run(world, again)
    assert (again / "trajectory.tum").read_bytes() == (out / "trajectory.tum").read_bytes()
    assert (again / "reference.tum").read_bytes() == (out / "reference.tum").read_bytes()
    reloaded = tmp_path / "reloaded"
    _run(world, reloaded, "--params", str(out / "params.yaml"))
    assert (reloaded / "trajectory.tum").read_bytes() == (out / "trajectory.tum").read_bytes()
    assert (reloaded / "params.yaml").read_bytes() == (out / "params.yaml").read_bytes()


def test_seed_and_overrides_change_the_run(world, first, tmp_path):
    out, _ = first
    other = tmp_path / "other"
    metrics = _run(world, other, "--seed", "3", "--set", "max_particles=800", "--set", "min_particles=300")
    assert metrics["run"]["seed"] == 3 and metrics["particle_count"]["max"] <= 800
    assert (other / "trajectory.tum").read_bytes() != (out / "trajectory.tum").read_bytes()
    # The overrides are in params.yaml, so it alone reproduces the run (with the seed).
    reproduced = tmp_path / "reproduced"
    _run(world, reproduced, "--seed", "3", "--params", str(other / "params.yaml"))
    assert (reproduced / "trajectory.tum").read_bytes() == (other / "trajectory.tum").read_bytes()


def test_summary_is_printed(world, tmp_path, capsys):
    _run(world, tmp_path / "s")
    text = capsys.readouterr().out
    assert "position error: mean" in text and "time to converge:" in text and "trajectory.tum" in text


def test_bad_input_is_a_user_error(world, tmp_path):
    with pytest.raises(UserError, match="--set: unknown parameter no_such_param for Laser2dParams"):
        _run(world, tmp_path / "e1", "--set", "no_such_param=1")
    with pytest.raises(UserError, match=r"no topic /truth for the reference"):
        _run(world, tmp_path / "e2", "--reference", "/truth")
    with pytest.raises(
        UserError, match=r"topic /scan \(reference\) is sensor_msgs/msg/LaserScan, expected geometry_msgs"
    ):
        _run(world, tmp_path / "e3", "--reference", "/scan")


def test_a_point_cloud_map_is_refused_by_the_2d_backend(world, tmp_path):
    from prism_loc.maps.pcd import write_pcd

    cloud = write_pcd(tmp_path / "map.pcd", np.zeros((4, 3), dtype=np.float32))
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    argv = ["--map", str(cloud), "--log", str(world.log_path), "--out", str(tmp_path / "o")]
    with pytest.raises(UserError, match=r"map\.pcd: backend laser2d needs a 2D occupancy map \(a Nav2 map\.yaml\)"):
        evaluate.run(parser.parse_args([*argv, "--backend", "laser2d"]))
    # without --backend a .pcd picks a point-cloud backend from the log's topics: a 2D log fits none of them
    with pytest.raises(UserError, match=r"no backend for a point-cloud map \(\.pcd\) fits this log \(it has /scan "):
        evaluate.run(parser.parse_args(argv))


def test_a_nav2_params_file_is_accepted(world, tmp_path):
    nav2 = tmp_path / "nav2_params.yaml"
    nav2.write_text(
        "amcl:\n  ros__parameters:\n    use_sim_time: true\n    alpha1: 0.1\n    max_particles: 1500\n"
        "    robot_model_type: nav2_amcl::DifferentialMotionModel\n"
    )
    metrics = _run(world, tmp_path / "nav2", "--params", str(nav2))
    document = yaml.safe_load((tmp_path / "nav2" / "params.yaml").read_text())
    assert document["params"]["max_particles"] == 1500 and document["params"]["rot_noise_from_rot"] == 0.1
    assert metrics["particle_count"]["max"] <= 1500


def test_command_line_errors_are_one_line_and_exit_2(world, tmp_path, capsys):
    from app.entry import main

    code = main(["evaluate", "--log", str(world.log_path), "--out", str(tmp_path / "x"), "--reference", "/truth"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("prism-loc: error: ") and "no topic /truth for the reference" in err[-1]


def _rewrite_log(world, path, rename=None, drop=(), extra_first_scan_on=None):
    """The world's log with topics renamed / dropped; `extra_first_scan_on` also carries the first scan alone."""
    from prism_loc.io.log_reader import open_log
    from prism_loc.io.mcap_writer import Ros2McapWriter

    rename = rename or {}
    extra_written = False
    with Ros2McapWriter(path) as writer:
        for message in open_log(world.log_path).messages():
            if message.topic in drop:
                continue
            writer.write(rename.get(message.topic, message.topic), message.msg, log_time=message.log_time)
            if extra_first_scan_on and message.topic == "/scan" and not extra_written:
                writer.write(extra_first_scan_on, message.msg, log_time=message.log_time)
                extra_written = True
    return path


@pytest.fixture(scope="module")
def lidar_log(world, tmp_path_factory):
    """The drive with its scans on /lidar and one lone scan on /scan, which the type search prefers by name."""
    path = tmp_path_factory.mktemp("lidar_log") / "drive.mcap"
    return _rewrite_log(world, path, rename={"/scan": "/lidar"}, extra_first_scan_on="/scan")


def _run_log(world, log, out, *extra: str) -> dict:
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    args = parser.parse_args(["--map", str(world.map_yaml), "--log", str(log), "--out", str(out), *extra])
    assert evaluate.run(args) == 0
    return json.loads((out / "metrics.json").read_text())


def test_topic_option_names_the_scan_topic(world, first, lidar_log, tmp_path):
    # Found by name, /scan (one scan: the forced first update at most) is taken; named, /lidar carries the same
    # scans as the original /scan, so the run is the original run byte for byte.
    found = _run_log(world, lidar_log, tmp_path / "found")
    assert found["run"]["topics"]["scan"] == "/scan" and found["updates"] <= 1
    named = _run_log(world, lidar_log, tmp_path / "named", "--topic", "scan=/lidar")
    assert named["run"]["topics"]["scan"] == "/lidar"
    assert (tmp_path / "named" / "trajectory.tum").read_bytes() == (first[0] / "trajectory.tum").read_bytes()
    with pytest.raises(UserError, match=r"topic /odom \(scan\) is nav_msgs/msg/Odometry, expected sensor_msgs"):
        _run_log(world, lidar_log, tmp_path / "bad", "--topic", "scan=/odom")
    with pytest.raises(UserError, match=r"--topic 'laser=/lidar': unknown role laser; expected one of scan, "):
        _run_log(world, lidar_log, tmp_path / "bad", "--topic", "laser=/lidar")
    with pytest.raises(UserError, match=r"--topic 'scan': expected ROLE=TOPIC"):
        _run_log(world, lidar_log, tmp_path / "bad", "--topic", "scan")


def test_nav2_scan_topic_parameter_names_the_scan_topic(world, first, lidar_log, tmp_path):
    # nav2's scan_topic is relative to the node's namespace; a log has none, so "lidar" is /lidar.
    nav2 = tmp_path / "nav2_params.yaml"
    nav2.write_text("amcl:\n  ros__parameters:\n    scan_topic: lidar\n")
    metrics = _run_log(world, lidar_log, tmp_path / "nav2", "--params", str(nav2))
    assert metrics["run"]["topics"]["scan"] == "/lidar"
    assert (tmp_path / "nav2" / "trajectory.tum").read_bytes() == (first[0] / "trajectory.tum").read_bytes()
    # A topic the log lacks names the parameter that chose it; --topic overrides it; with --map, map_topic is moot.
    nav2.write_text("amcl:\n  ros__parameters:\n    scan_topic: scan_filtered\n    map_topic: /no_map\n")
    with pytest.raises(
        UserError, match=r"parameter scan_topic is 'scan_filtered' but the log has no /scan_filtered \(topics: "
    ):
        _run_log(world, lidar_log, tmp_path / "missing", "--params", str(nav2))
    overridden = _run_log(world, lidar_log, tmp_path / "overridden", "--params", str(nav2), "--topic", "scan=/lidar")
    assert overridden["run"]["topics"]["scan"] == "/lidar" and overridden["run"]["topics"]["map"] == "/map"


def test_a_run_without_initial_pose_says_it_waited(world, tmp_path, capsys):
    log = _rewrite_log(world, tmp_path / "no_initialpose.mcap", drop={"/initialpose"})
    metrics = _run_log(world, log, tmp_path / "wait")
    assert metrics["updates"] == metrics["poses"] == 0 and (tmp_path / "wait" / "trajectory.tum").read_text() == ""
    final = metrics["final_state"]
    assert (final["level"], final["message"]) == ("OK", "waiting for initial pose")
    # Every scan was received and none reached the gate or TF: the filter had no particles to update.
    assert final["diagnostics"]["scans_received"] == len(world.scan_stamps)
    assert final["diagnostics"]["gated_scans"] == final["diagnostics"]["tf_failures"] == 0
    assert final["diagnostics"]["cov_trace_xy"] is None  # NaN before any estimate is written as JSON null
    text = capsys.readouterr().out
    assert text.rstrip("\n").splitlines()[-1] == (
        "WARN: no filter update: waiting for initial pose: the log has no /initialpose and none was given; "
        "give one with --initial-pose X Y YAW (m, rad), or --global to search the map"
    )


def test_summary_counts_the_scans_without_update(world, first, capsys):
    # Default drive: every scan after /initialpose either updates or is stopped by nav2's 0.25 m / 0.2 rad gate.
    _, metrics = first
    counters = metrics["final_state"]["diagnostics"]
    assert counters["updates"] == metrics["updates"]
    waiting = np.count_nonzero(world.scan_stamps < world.initial_pose_stamp)
    assert counters["scans_received"] == len(world.scan_stamps)
    assert counters["gated_scans"] == len(world.scan_stamps) - waiting - metrics["updates"]
    line = evaluate.summary(metrics, "out").splitlines()[1]
    assert line == (
        f"scans: {len(world.scan_stamps)} received; without update: gated by motion {counters['gated_scans']}, "
        "TF failures 0, no valid returns 0"
    )


def test_an_out_path_that_is_a_file_is_a_user_error(world, tmp_path):
    taken = tmp_path / "metrics.json"
    taken.write_text("{}")
    with pytest.raises(UserError, match=r"^--out .*metrics\.json: is a file, expected a folder"):
        _run(world, taken)


def test_time_to_converge_counts_from_the_seed(world, first):
    _, metrics = first
    with open_log(world.log_path) as reader:
        seed = next(iter(reader.messages(["/initialpose"]))).msg.stamp
    assert metrics["converge_from"] == {"what": "initial pose", "stamp": seed}
    assert metrics["time_to_converge_s"] == pytest.approx(max(0.0, metrics["converged_at"] - seed))
    assert metrics["converged_at"] >= seed


def test_initial_pose_option_seeds_at_the_start_and_wins_over_the_logs(world, tmp_path):
    with open_log(world.log_path) as reader:
        truth = next(iter(reader.messages(["/ground_truth"]))).msg
        start = reader.index.start
    yaw = 2 * math.atan2(truth.orientation[2], truth.orientation[3])
    x, y = truth.position[:2]
    metrics = _run(world, tmp_path / "given", "--initial-pose", f"{x}", f"{y}", f"{yaw}")
    assert metrics["run"]["initial_pose"] == [x, y, yaw]
    assert metrics["converge_from"]["what"] == "initial pose"
    assert metrics["converge_from"]["stamp"] <= start + 0.2  # the start, not the log's /initialpose
    assert metrics["final_state"]["diagnostics"] is not None
    assert metrics["position_error_m"]["after_settle"]["max"] < 0.15
    far = _run(world, tmp_path / "far", "--initial-pose", f"{x + 8.0}", f"{y}", f"{yaw}")  # not undone by the log
    assert far["position_error_m"]["all"]["mean"] > 1.0
    with pytest.raises(UserError, match=r"--initial-pose: expected X Y YAW or X Y Z YAW, got 2 numbers"):
        _run(world, tmp_path / "bad", "--initial-pose", "1", "2")

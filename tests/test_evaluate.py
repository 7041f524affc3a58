"""`evaluate` on a seeded simulated drive: the files it writes, their byte-for-byte reproducibility (same
seed; `--params OUT/params.yaml`), metrics that agree with an independent computation, and errors."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import yaml
from sim_fixtures import make_sim_world

from app.commands import evaluate
from prism_loc.errors import UserError
from prism_loc.evaluation.tum import read_tum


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
    assert len(trajectory) == metrics["updates"] > 20
    # Every line is a filter update at a scan's header stamp.
    assert set(trajectory.stamps.tolist()) <= set(world.scan_stamps.tolist())
    assert metrics["run"]["seed"] == 0 and metrics["run"]["backend"] == "laser2d"
    assert metrics["run"]["log"] == str(world.log_path.resolve())
    assert metrics["reference_topic"] == "/ground_truth"
    assert metrics["reference"]["matched_updates"] == metrics["updates"]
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


def test_same_seed_same_bytes_and_params_file_reproduces(world, first, tmp_path):
    out, _ = first
    again = tmp_path / "again"
    _run(world, again)
    assert (again / "trajectory.tum").read_bytes() == (out / "trajectory.tum").read_bytes()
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
    args = parser.parse_args(["--map", str(cloud), "--log", str(world.log_path), "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match=r"map\.pcd: backend laser2d needs a 2D occupancy map \(a Nav2 map\.yaml\)"):
        evaluate.run(args)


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

"""`evaluate --global` end to end on the seeded twin-rooms drive: no initial pose (the log's /initialpose at
0.5 s is not read), trajectory.tum from the commit on, the "relocalization" object of metrics.json with
numbers checked against the simulator's truth, an ambiguous run, and byte-for-byte determinism."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import numpy as np
import pytest
from sim_fixtures import make_sim_world
from test_evaluate import _run  # the command parsed and run as on the command line
from test_global_localization import STAND_STILL, TWIN_WORLD

from app.commands import evaluate
from prism_loc import backends
from prism_loc.errors import UserError
from prism_loc.evaluation.reference import pose_errors
from prism_loc.evaluation.relocalization import RIGHT_COMMIT_POSITION, RIGHT_COMMIT_YAW
from prism_loc.evaluation.tum import read_tum
from prism_loc.params import param


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return make_sim_world(tmp_path_factory, **TWIN_WORLD)


@pytest.fixture(scope="module")
def first(twin, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_global")
    return out, _run(twin, out, "--global")


def test_trajectory_starts_at_the_commit_and_the_log_initial_pose_is_ignored(twin, first):
    out, metrics = first
    reloc = metrics["relocalization"]
    trajectory = read_tum(out / "trajectory.tum")
    assert reloc["state"] == "committed"
    # A row per scan from the commit (its first update) on.
    assert trajectory.stamps[0] == reloc["commit_stamp"] == metrics["update_stamps"][0]
    assert trajectory.stamps.tolist() == twin.scan_stamps[twin.scan_stamps >= reloc["commit_stamp"]].tolist()
    assert len(trajectory) == metrics["poses"] >= metrics["updates"] > 20  # an update at every scan that moved
    # Fed, the /initialpose at 0.5 s would have started tracking there; ignored, nothing comes before the
    # commit, which the 5 s of standing in an aliased room push past STAND_STILL.
    assert twin.initial_pose_stamp - twin.start_stamp == 0.5
    assert reloc["commit_time_s"] == pytest.approx(reloc["commit_stamp"] - twin.start_stamp)
    assert reloc["commit_time_s"] > STAND_STILL
    assert reloc["started_stamp"] == twin.scan_stamps[0]  # started at the first scan
    assert metrics["run"]["global"] is True and metrics["run"]["log_initial_pose_used"] is False
    assert "/initialpose" not in metrics["skipped"]["messages_per_topic"]
    assert metrics["settle_from"] == "relocalization commit"


def test_relocalization_report_agrees_with_the_truth(twin, first):
    _, metrics = first
    reloc = metrics["relocalization"]
    truth = twin.truth_at(reloc["commit_stamp"])
    position, yaw = pose_errors(np.array([reloc["committed_pose"]]), truth.reshape(1, 3))
    check = reloc["commit_check"]
    assert check["right"] is True
    assert (check["position_tolerance_m"], check["yaw_tolerance_rad"]) == (RIGHT_COMMIT_POSITION, RIGHT_COMMIT_YAW)
    # /ground_truth is the truth sampled at 30 Hz: interpolated at the commit it differs by well under 1 mm.
    assert check["position_error_m"] == pytest.approx(position[0], abs=1e-3) and position[0] < 0.2
    assert check["yaw_error_rad"] == pytest.approx(yaw[0], abs=1e-3) and yaw[0] < 0.05
    candidates = reloc["candidates"]
    assert len(candidates) >= 2  # the two twins at least
    assert sum(c["posterior"] for c in candidates) == pytest.approx(1.0)
    assert max(c["posterior"] for c in candidates) >= 0.95
    assert all(0.0 <= c["score"] <= 1.0 and len(c["pose"]) == 3 for c in candidates)
    assert reloc["committed_pose"] in [c["pose"] for c in candidates]
    # Every scan up to the commit was either evidence or skipped (for want of motion), the first at its start.
    scans_until_commit = int(np.count_nonzero(twin.scan_stamps <= reloc["commit_stamp"]))
    assert reloc["scans_used"] + reloc["scans_skipped"] == scans_until_commit
    assert reloc["skipped_reasons"] == {"waiting for motion": reloc["scans_skipped"]}
    assert reloc["scans_skipped"] >= 45  # at least the 5 s of standing at 10 Hz
    assert 0.0 < reloc["search_time_s"] < 30.0
    # After settling counts from the commit.
    stamps = read_tum(first[0] / "trajectory.tum").stamps
    settled = np.count_nonzero(stamps >= reloc["commit_stamp"] + metrics["settle_time_s"])
    assert metrics["position_error_m"]["after_settle"]["count"] == settled
    assert metrics["position_error_m"]["after_settle"]["max"] <= 0.15


def test_same_seed_same_files(twin, first, tmp_path):
    out, metrics = first
    _run(twin, tmp_path / "again", "--global")
    assert (tmp_path / "again" / "trajectory.tum").read_bytes() == (out / "trajectory.tum").read_bytes()
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    a, b = dict(metrics["relocalization"]), dict(again["relocalization"])
    a.pop("search_time_s"), b.pop("search_time_s")  # wall-clock time: the only number allowed to differ
    assert a == b
    # params.yaml records global_localization_at_start, so it and --global reproduce the run.
    _run(twin, tmp_path / "reloaded", "--global", "--params", str(out / "params.yaml"))
    assert (tmp_path / "reloaded" / "trajectory.tum").read_bytes() == (out / "trajectory.tum").read_bytes()


def test_ambiguous_run_writes_no_pose_and_says_so(twin, tmp_path, capsys):
    # Two counted scans run out while the robot is still inside twin_a: the twins cannot be told apart.
    metrics = _run(twin, tmp_path / "amb", "--global", "--set", "bbs_verify_max_scans=2")
    reloc = metrics["relocalization"]
    assert reloc["state"] == "ambiguous" and metrics["updates"] == metrics["poses"] == 0
    assert (tmp_path / "amb" / "trajectory.tum").read_text() == ""
    assert reloc["commit_stamp"] is None and reloc["committed_pose"] is None and reloc["commit_check"] is None
    assert reloc["scans_used"] == 1 + 2 and max(c["posterior"] for c in reloc["candidates"]) < 0.95
    # Not re-seeded: every later scan is skipped as decided.
    assert reloc["skipped_reasons"]["decided"] > 0
    assert reloc["scans_used"] + reloc["scans_skipped"] == len(twin.scan_stamps)
    assert "relocalization: ambiguous after 3 scans" in capsys.readouterr().out


def test_a_log_that_ends_while_verifying_is_reported_ambiguous(tmp_path_factory, tmp_path, capsys):
    # 8 s, 6.5 of them standing inside twin_a: the search runs, then the motion gate holds every scan until the
    # log ends (1.5 s of driving is under the 3 counted scans 0.3 m apart): undecided, i.e. ambiguous.
    short = make_sim_world(tmp_path_factory, layout="twin_rooms", seed=0, duration=8.0, stand_still=6.5)
    metrics = _run(short, tmp_path / "short", "--global")
    reloc = metrics["relocalization"]
    assert reloc["state"] == "ambiguous" and reloc["commit_stamp"] is None and metrics["updates"] == 0
    assert reloc["undecided_at_end"].startswith(("verifying", "pending"))
    assert len(reloc["candidates"]) >= 2  # both twins are still in the running
    assert f"the log ended while {reloc['undecided_at_end']}" in capsys.readouterr().out


def test_summary_reports_the_commit(twin, tmp_path, capsys):
    _run(twin, tmp_path / "s", "--global")
    text = capsys.readouterr().out
    assert "relocalization: committed after" in text and "; right: " in text


@dataclass(frozen=True)
class _PlainParams:  # a backend's parameters without global_localization_at_start
    particles: int = param(100, doc="particles", group="filter", low=1, high=1000, step=1)


def test_global_needs_a_backend_that_can(twin, tmp_path, monkeypatch):
    class NoSearch:
        Params = _PlainParams

    monkeypatch.setitem(backends.BACKENDS, "nosearch", NoSearch)
    with pytest.raises(UserError, match="--global: backend nosearch has no global localization"):
        _run(twin, tmp_path / "x", "--global", "--backend", "nosearch")


def test_real_turtlebot_log_commits_to_the_right_place(shared_data, tmp_path):
    """Olin TurtleBot 4, no initial pose: README says its odom frame is aligned with mac_1st_floor_9_23, so /odom
    is the reference here; the commit must be "right" by the report's own bound (0.5 m, 0.2 rad)."""
    folder = shared_data / "olin-mac-turtlebot4"
    args = ["--map", str(folder / "mac_1st_floor_9_23.yaml"), "--log", str(folder / "macfirst_floor_take_2.mcap")]
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    evaluate.run(parser.parse_args([*args, "--out", str(tmp_path), "--global", "--reference", "/odom"]))
    reloc = json.loads((tmp_path / "metrics.json").read_text())["relocalization"]
    assert reloc["state"] == "committed" and reloc["commit_check"]["right"] is True, reloc["commit_check"]
    # The odometry first moves 10.5 s into the log: the scans until then (357 scans in 46.2 s, 7.7 Hz, so about
    # 80) are all skipped for want of motion, and three counted ones once it drives commit.
    assert reloc["skipped_reasons"] == {"waiting for motion": reloc["scans_skipped"]}
    assert reloc["scans_skipped"] >= 75 and reloc["commit_time_s"] > 10.5
    assert reloc["scans_used"] == 1 + 3

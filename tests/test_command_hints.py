"""What the headless commands tell a newcomer: register's target must be a .pcd, evaluate without a pose ends with a
WARN and the --initial-pose hint, tune finds /ground_truth as evaluate does, and the tune report calls a failed trial
failed. The logs are the first seconds of the bundled 2D sample (tests/log_subset.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from log_subset import subset_log

from app.entry import main
from prism_loc.tuning.objective import FAILURE_PENALTY
from prism_loc.tuning.report import TrialRow, render

ROOT = Path(__file__).resolve().parents[1]
MAP_2D = ROOT / "maps" / "sample" / "map.yaml"
LOG_2D = ROOT / "maps" / "sample" / "drive.mcap"
SENSORS = ("/scan", "/odom", "/tf", "/tf_static", "/map")


@pytest.fixture(scope="module")
def short_logs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("short")
    # 3 s of the 60 s sample (30 scans): enough for a replay to start and end, cheap to run
    cuts = {
        "no_initialpose": (*SENSORS, "/ground_truth"),
        "no_reference": (*SENSORS, "/initialpose"),
        "whole": (*SENSORS, "/initialpose", "/ground_truth"),
    }
    return {name: subset_log(LOG_2D, folder / f"{name}.mcap", topics, seconds=3.0) for name, topics in cuts.items()}


def test_register_says_the_target_must_be_a_pcd(capsys):
    assert main(["register", "--target", str(MAP_2D), "--source", "scan.pcd"]) == 2
    assert capsys.readouterr().err == (
        f"prism-loc: error: {MAP_2D}: --target expects a .pcd point cloud, got .yaml "
        "(a Nav2 map is a 2D grid; register aligns 3D clouds)\n"
    )


def test_evaluate_without_any_pose_ends_with_a_warn_and_the_initial_pose_hint(short_logs, tmp_path, capsys):
    argv = ["evaluate", "--map", str(MAP_2D), "--log", str(short_logs["no_initialpose"]), "--out", str(tmp_path)]
    assert main(argv) == 0  # the files are written; they are empty, and the last line says why
    last = capsys.readouterr().out.rstrip("\n").splitlines()[-1]
    assert last == (
        "WARN: no filter update: waiting for initial pose: the log has no /initialpose and none was given; "
        "give one with --initial-pose X Y YAW (m, rad), or --global to search the map"
    )


def test_tune_finds_ground_truth_without_reference_as_evaluate_does(short_logs, tmp_path, capsys):
    pytest.importorskip("optuna")
    base = ["tune", "--map", str(MAP_2D), "--space", "sigma_hit", "--trials", "0", "--no-evaluate"]
    # --trials 0 opens every log (the reference must be found) and writes the report of the empty study
    assert main([*base, "--log", str(short_logs["whole"]), "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "report.html").exists()
    log = str(short_logs["no_reference"])
    assert main([*base, "--log", log, "--out", str(tmp_path / "b")]) == 2
    assert capsys.readouterr().err.endswith(
        f"prism-loc: error: {log}: no reference topic to score against (give --reference TOPIC)\n"
    )


def test_the_tune_report_calls_a_failed_trial_failed_not_complete():
    rows = [
        TrialRow(0, "COMPLETE", (0.05,), {"sigma_hit": 0.1}, extra={"failed_runs": 0, "runs": 2}),
        TrialRow(
            1,
            "COMPLETE",
            (FAILURE_PENALTY,),
            {"sigma_hit": 4.0},
            "did not converge",
            extra={"failed_runs": 2, "runs": 2},
        ),
        TrialRow(2, "FAIL", None, {"sigma_hit": 3.0}, "interrupted"),
    ]
    page = render("t", rows, ["position_rmse"], {}, "method", rows[0])
    assert "<li>trial 1 (failed: 2 of 2 runs): did not converge</li>" in page
    assert "<li>trial 2 (FAIL): interrupted</li>" in page and "(COMPLETE)" not in page

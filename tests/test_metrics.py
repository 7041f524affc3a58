"""Reference interpolation and error metrics, on hand-built trajectories whose answers are derived below."""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.evaluation.metrics import compute_metrics, converged_at, error_stats
from prism_loc.evaluation.reference import ReferencePath, pose_errors


def test_interpolation_is_linear_and_yaw_takes_the_short_arc():
    # From (0, 0, 3.0) at t=0 to (1, 2, -3.0) at t=1: the short arc from 3.0 to -3.0 goes through pi
    # (a step of 2*pi - 6 = 0.2832 rad), so at t=0.5 yaw = 3.0 + 0.1416 = 3.1416 (= pi, wrapped to -pi).
    ref = ReferencePath(np.array([0.0, 1.0]), np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0]]))
    poses, matched = ref.interpolate(np.array([0.5, 0.25]))
    assert matched.tolist() == [True, True]
    np.testing.assert_allclose(poses[0, :2], [0.5, 1.0])
    assert abs(np.cos(poses[0, 2]) - np.cos(np.pi)) < 1e-12
    np.testing.assert_allclose(poses[1], [0.25, 0.5, 3.0 + 0.25 * (2 * np.pi - 6.0)])


def test_no_extrapolation_beyond_max_gap():
    # Samples at 0, 0.05, ..., 1.0 (20 Hz), then one at 2.0: a 1 s hole. With max_bridge 0.5 s the hole is not
    # interpolated: only queries within 0.1 s of a sample match.
    t = np.arange(0, 21) * 0.05
    ref = ReferencePath(np.concatenate([t, [2.0]]), np.column_stack([t, 0 * t, 0 * t]).tolist() + [[2.0, 0, 0]])
    query = np.array([-0.11, -0.09, 1.09, 1.11, 1.5, 1.91, 2.05, 2.2])
    poses, matched = ref.interpolate(query, max_gap=0.1, max_bridge=0.5)
    assert matched.tolist() == [False, True, True, False, False, True, True, False]
    # x = t on this path, extended linearly over the end segments up to 0.1 s
    np.testing.assert_allclose(poses[matched, 0], [-0.09, 1.09, 1.91, 2.05])
    assert np.all(np.isnan(poses[~matched]))
    # With the default max_bridge of 1 s the 1 s hole is bridged: x = 1.5 at t = 1.5.
    poses, matched = ref.interpolate(query)
    assert matched.tolist() == [False, True, True, True, True, True, True, False]
    assert poses[4, 0] == pytest.approx(1.5)


def test_unsorted_reference_is_sorted():
    ref = ReferencePath(np.array([1.0, 0.0]), np.array([[1.0, 0, 0], [0.0, 0, 0]]))
    assert ref.stamps.tolist() == [0.0, 1.0]
    poses, _ = ref.interpolate(np.array([0.3]))
    assert poses[0, 0] == pytest.approx(0.3)


def test_pose_errors_wrap_yaw():
    position, yaw = pose_errors(np.array([[3.0, 4.0, np.pi - 0.1]]), np.array([[0.0, 0.0, -np.pi + 0.1]]))
    assert position.tolist() == [5.0]
    assert yaw[0] == pytest.approx(0.2)


def test_error_stats_against_the_formula():
    # errors 1, 2, 3, 4: mean 2.5, median (2 + 3) / 2 = 2.5, RMSE sqrt((1 + 4 + 9 + 16) / 4) = sqrt(7.5)
    stats = error_stats(np.array([4.0, 1.0, 3.0, 2.0]))
    assert stats == {"mean": 2.5, "median": 2.5, "rmse": pytest.approx(np.sqrt(7.5)), "max": 4.0, "count": 4}
    assert error_stats(np.array([3.0, 1.0, 10.0]))["median"] == 3.0
    assert error_stats(np.array([])) is None


def test_converged_at_is_the_start_of_the_last_good_run():
    stamps = np.arange(6.0)
    assert converged_at(stamps, np.array([0.5, 0.1, 0.2, 0.1, 0.05, 0.1]), 0.15) == 3.0  # 0.2 at t=2 is the last bad
    assert converged_at(stamps, np.full(6, 0.1), 0.15) == 0.0
    assert converged_at(stamps, np.array([0.1] * 5 + [0.2]), 0.15) is None


def test_compute_metrics_on_a_known_offset():
    # Reference drives x = t at 30 Hz for 20 s; the estimate is 0.3 m off for t < 5 and 0.1 m off after, with
    # yaw off by 0.02 rad throughout. Updates at 10 Hz from t = 0.05 s.
    t_ref = np.arange(0, 20.0 + 1e-9, 1 / 30)
    ref = ReferencePath(t_ref, np.column_stack([t_ref, 0 * t_ref, 0 * t_ref]))
    t = 0.05 + np.arange(0, 200) * 0.1
    offset = np.where(t < 5.0, 0.3, 0.1)
    poses = np.column_stack([t, offset, np.full_like(t, 0.02)])
    metrics = compute_metrics(t, poses, np.full(len(t), 500), np.linspace(1, 3, len(t)), ref, start=0.0)
    assert metrics["updates"] == 200
    assert metrics["reference"]["matched_updates"] == 200
    position = metrics["position_error_m"]
    # 50 updates (t < 5) at 0.3 m and 150 at 0.1 m: mean (15 + 15) / 200 = 0.15, RMSE sqrt((50*0.09 + 150*0.01)/200)
    assert position["all"]["mean"] == pytest.approx(0.15)
    assert position["all"]["rmse"] == pytest.approx(np.sqrt((50 * 0.09 + 150 * 0.01) / 200))
    assert position["after_settle"]["count"] == 100  # t >= 10 s: 10.05 .. 19.95
    assert position["after_settle"]["max"] == pytest.approx(0.1)
    assert metrics["yaw_error_rad"]["all"]["max"] == pytest.approx(0.02)
    assert metrics["converged_at"] == pytest.approx(5.05)
    assert metrics["time_to_converge_s"] == pytest.approx(5.05)
    assert metrics["particle_count"] == {"mean": 500.0, "min": 500.0, "max": 500.0}
    assert metrics["update_ms"]["median"] == pytest.approx(2.0)


def test_updates_outside_the_reference_are_counted_not_scored():
    ref = ReferencePath(np.array([0.0, 1.0]), np.zeros((2, 3)))
    t = np.array([0.5, 1.05, 5.0])
    metrics = compute_metrics(t, np.zeros((3, 3)) + [1.0, 0, 0], np.ones(3), np.ones(3), ref)
    assert metrics["reference"] == {
        "samples": 2,
        "matched_poses": 2,
        "unmatched_poses": 1,
        "matched_updates": 2,
        "unmatched_updates": 1,
    }
    assert metrics["position_error_m"]["all"]["count"] == 2
    assert compute_metrics(t, np.zeros((3, 3)), np.ones(3), np.ones(3), None)["reference"] is None


def test_errors_are_at_the_trajectory_and_at_updates_apart():
    # Reference x = t on [0, 10] s. Updates at t = 1, 5 with 0.2 m error; the trajectory (every scan) at
    # t = 1, 2, ..., 9 is 0.2 m off at the updates and 0.4 m off between them. Trajectory: mean
    # (2 * 0.2 + 7 * 0.4) / 9 = 3.2 / 9; at the updates: 0.2. Settling from start 0 after 4 s: t >= 4 s, i.e.
    # 6 trajectory rows (4 .. 9) and one update (5).
    t_ref = np.arange(0, 10.0 + 1e-9, 0.05)
    ref = ReferencePath(t_ref, np.column_stack([t_ref, 0 * t_ref, 0 * t_ref]))
    updates = np.array([1.0, 5.0])
    rows = np.arange(1.0, 10.0)
    offset = np.where(np.isin(rows, updates), 0.2, 0.4)
    metrics = compute_metrics(
        updates,
        np.column_stack([updates, [0.2, 0.2], [0, 0]]),
        np.ones(2),
        np.ones(2),
        ref,
        start=0.0,
        settle_time=4.0,
        trajectory=(rows, np.column_stack([rows, offset, 0 * rows])),
    )
    assert (metrics["updates"], metrics["poses"], metrics["update_stamps"]) == (2, 9, [1.0, 5.0])
    assert metrics["reference"]["matched_poses"] == 9 and metrics["reference"]["matched_updates"] == 2
    assert metrics["position_error_m"]["all"]["mean"] == pytest.approx(3.2 / 9)
    assert metrics["position_error_m"]["after_settle"]["count"] == 6
    assert metrics["at_updates"]["position_error_m"]["all"] == pytest.approx(
        {"mean": 0.2, "median": 0.2, "rmse": 0.2, "max": 0.2, "count": 2}
    )
    assert metrics["at_updates"]["position_error_m"]["after_settle"]["count"] == 1
    # Never within 0.15 m: not converged, at the rows or at the updates.
    assert metrics["converged_at"] is None and metrics["at_updates"]["converged_at"] is None

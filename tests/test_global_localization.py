"""Global relocalization inside laser2d, driven by a Session over seeded simulated drives.

The bounds are the issue's: no commit while the robot stands in one of two identical rooms, the right twin
once it has driven out, a unique start committed within 0.2 m and 0.05 rad, and laser2d's tracking bounds
(0.15 m, 0.05 rad) after the commit. Truth is the simulator's 300 Hz trajectory (`SimWorld.truth_at`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from sim_fixtures import make_sim_world

from prism_loc.evaluation.reference import pose_errors
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams
from prism_loc.replay.session import Session

STAND_STILL = 5.0  # s the robot stands in twin_a before driving out
TWIN_WORLD = {"layout": "twin_rooms", "stand_still": STAND_STILL, "duration": 40.0}  # shared with test_evaluate_global
COMMIT_TOLERANCE = (0.2, 0.05)  # m, rad: the bound on a committed pose
# laser2d's tracking bounds (test_laser2d_accuracy.py), with its settling window counted from the commit
# instead of the /initialpose: the filter is seeded at the commit with the same spread (initial_std_*) as
# from an initial pose, from a pose closer than the simulator's /initialpose (0.2 m off), so the window that
# suffices there suffices here.
SETTLE_AFTER_COMMIT = 10.0  # s
MAX_POSITION_ERROR = 0.15  # m
MAX_YAW_ERROR = 0.05  # rad


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return make_sim_world(tmp_path_factory, **TWIN_WORLD)


@pytest.fixture(scope="module")
def rooms(tmp_path_factory):
    return make_sim_world(tmp_path_factory)  # the default world: a unique start pose


def global_session(world, **changes) -> Session:
    """laser2d with global localization at start and the log's /initialpose not read."""
    params = Laser2dParams(global_localization_at_start=True, **changes)
    return Session(world.log_path, grid=world.grid, params=params, use_log_initial_pose=False)


def run_recording_status(session: Session) -> list[tuple[float, str | None, bool]]:
    """(stamp, relocalization status, updated) after every scan to the end of the log."""
    out = []
    while (step := session.step()) is not None:
        if step.topic == "/scan":
            out.append((step.stamp, session.estimator.state().relocalization, step.update is not None))
    return out


def in_room(world, xy: np.ndarray, name: str) -> bool:
    r0, c0, r1, c1 = world.building.room(name).box
    row, col = world.grid.world_to_cell(xy)
    return bool(r0 <= row < r1 and c0 <= col < c1)


def commit_errors(state, truth: np.ndarray) -> tuple[float, float]:
    committed = state.candidates[int(state.diagnostics["reloc_committed_index"])]
    position, yaw = pose_errors(committed.reshape(1, 3), truth.reshape(1, 3))
    return float(position[0]), float(yaw[0])


@pytest.fixture(scope="module")
def twin_run(twin):
    session = global_session(twin)
    return session, run_recording_status(session)


def test_twin_rooms_wait_while_standing_commit_to_the_right_twin_then_track(twin, twin_run):
    session, statuses = twin_run
    standing = [s for s in statuses if s[0] < twin.start_stamp + STAND_STILL]
    assert len(standing) >= 45  # 10 Hz for 5 s
    assert {status for _, status, _ in standing} == {"pending: waiting for motion"}
    assert not any(updated for _, _, updated in standing)  # no filter update while relocalizing
    committed = [s for s in statuses if s[1] == "committed"]
    commit_stamp = committed[0][0]
    state = session.estimator.state()
    assert state.diagnostics["reloc_committed_stamp"] == commit_stamp
    assert not in_room(twin, twin.truth_at(commit_stamp)[:2], "twin_a")  # decided once out of the twin
    position, yaw = commit_errors(state, twin.truth_at(commit_stamp))
    assert position < COMMIT_TOLERANCE[0] and yaw < COMMIT_TOLERANCE[1], (position, yaw)
    # Both twins were candidates; the wrong one ends with almost no posterior.
    assert len(state.candidates) >= 2 and np.sort(state.candidate_posteriors)[-1] >= 0.95
    # The filter starts at the commit scan itself and tracks from there.
    updates = session.update_arrays()
    assert updates.stamp[0] == commit_stamp and all(updated for s, _, updated in statuses if s == commit_stamp)
    position, yaw = pose_errors(updates.pose, twin.truth_at(updates.stamp))
    settled = updates.stamp >= commit_stamp + SETTLE_AFTER_COMMIT
    assert np.count_nonzero(settled) >= 20
    assert position[settled].max() <= MAX_POSITION_ERROR and yaw[settled].max() <= MAX_YAW_ERROR
    assert state.initialized and state.message == "tracking"


def test_unique_start_is_committed_within_bounds_after_the_verification_scans(rooms):
    session = global_session(rooms)
    statuses = run_recording_status(session)
    assert statuses[0][1] == "pending: waiting for motion"  # the first scan is searched, then it waits
    commit_stamp = next(stamp for stamp, status, _ in statuses if status == "committed")
    state = session.estimator.state()
    position, yaw = commit_errors(state, rooms.truth_at(commit_stamp))
    assert position < COMMIT_TOLERANCE[0] and yaw < COMMIT_TOLERANCE[1], (position, yaw)
    assert state.diagnostics["reloc_scans_used"] == 1 + 3  # the search scan and bbs_verify_scans counted ones
    assert session.update_arrays().stamp[0] == commit_stamp


def test_on_demand_start_stops_the_filter_until_it_commits_and_replays_from_the_timeline(rooms):
    session = Session(rooms.log_path, grid=rooms.grid)  # tracking from the log's /initialpose
    session.run_until(rooms.start_stamp + 10.0)
    tracked = len(session.updates)
    event = session.start_global_localization()
    assert event.kind == "global_localization" and event.stamp == rooms.start_stamp + 10.0
    state = session.estimator.state()
    assert state.relocalization == "searching" and not state.initialized and state.particles is None
    assert state.message == "relocalization searching"
    statuses = run_recording_status(session)
    commit_stamp = next(stamp for stamp, status, _ in statuses if status == "committed")
    updates = session.update_arrays()
    assert not np.any((updates.stamp > rooms.start_stamp + 10.0) & (updates.stamp < commit_stamp))
    assert updates.stamp[tracked] == commit_stamp
    position, yaw = commit_errors(session.estimator.state(), rooms.truth_at(commit_stamp))
    assert position < COMMIT_TOLERANCE[0] and yaw < COMMIT_TOLERANCE[1]
    # The start is an event on the timeline: a restart replays it to the same numbers.
    first = updates.pose.copy()
    session.restart()
    session.run_to_end()
    np.testing.assert_array_equal(session.update_arrays().pose, first)


def test_an_initial_pose_cancels_a_running_relocalization(twin):
    session = global_session(twin)
    session.run_until(twin.start_stamp + 2.0)  # standing: pending
    assert session.estimator.state().relocalization == "pending: waiting for motion"
    truth = twin.truth_at(twin.start_stamp + 2.0)
    session.post_initial_pose(truth, np.diag([0.05**2, 0.05**2, 0.02**2]))
    state = session.estimator.state()
    assert state.relocalization is None and state.candidates is None and state.initialized
    session.run_until(twin.start_stamp + 3.0)
    assert len(session.updates) == 1  # the forced first update after the pose; standing, then gated
    assert session.estimator.state().relocalization is None  # not restarted by global_localization_at_start


def test_seek_through_a_relocalization_equals_an_uninterrupted_run(twin, twin_run):
    uninterrupted, _ = twin_run
    expected = uninterrupted.update_arrays()
    session = global_session(twin)  # snapshots every 2 s: several fall inside the relocalization
    session.run_until(twin.start_stamp + 8.0)  # verifying, not yet committed
    assert session.estimator.state().relocalization.startswith("verifying")
    session.seek(twin.start_stamp + 3.0)  # back into "pending"
    assert session.estimator.state().relocalization == "pending: waiting for motion"
    session.seek(twin.start_stamp + 25.0)  # forward past the commit
    session.seek(twin.start_stamp + 11.0)  # and back into the verification again
    session.run_to_end()
    got = session.update_arrays()
    np.testing.assert_array_equal(got.stamp, expected.stamp)
    np.testing.assert_array_equal(got.pose, expected.pose)
    a, b = session.estimator.state(), uninterrupted.estimator.state()
    np.testing.assert_array_equal(a.candidates, b.candidates)
    np.testing.assert_array_equal(a.candidate_posteriors, b.candidate_posteriors)


def test_set_params_rebuilds_the_matcher_only_for_its_table_fields(rooms):
    loc = Laser2dLocalizer(Laser2dParams(), rooms.grid)
    loc.start_global_localization(0.0)
    search = loc._reloc.search
    matcher = search.matcher
    loc.set_params(dataclasses.replace(loc.params, bbs_top_k=3, bbs_verify_scans=4))
    assert search.matcher is matcher and search.params.bbs_top_k == 3 and search.verifier.params.bbs_verify_scans == 4
    loc.set_params(dataclasses.replace(loc.params, bbs_likelihood_std=0.2))
    assert search.matcher is not matcher and search.matcher.params.bbs_likelihood_std == 0.2
    assert loc.state().relocalization == "searching"  # the running search survives the rebuild


def test_defaults_wait_for_an_initial_pose_and_build_no_tables(rooms):
    loc = Laser2dLocalizer(Laser2dParams(), rooms.grid)
    assert Laser2dParams().global_localization_at_start is False
    assert loc.state().relocalization is None and loc._reloc._search is None  # tables built only when needed

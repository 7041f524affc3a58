"""GlobalLocalizer end to end on simulated logs: unique start, twin rooms, motion gate, ambiguity, replay."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from prism_loc.backend import EstimatorState
from prism_loc.geometry import between, compose, wrap_angle
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.relocalization.global_localizer import GlobalLocalizer
from prism_loc.relocalization.params import RelocalizationParams
from prism_loc.sim.simulate import simulate2d
from prism_loc.tf_buffer import TfBuffer

TWIN_STAND_STILL = 5.0  # s the robot stands in twin_a before driving out
COMMIT_TOLERANCE = (0.2, 0.05)  # m, rad: the brief's bound on a committed pose


@dataclass
class LoggedScan:
    stamp: float
    points: np.ndarray  # (M, 2) valid endpoints in base_footprint
    odom: np.ndarray  # (3,) odom -> base_footprint at the stamp


def read_scans(log_path, base: str = "base_footprint") -> list[LoggedScan]:
    """The log's scans as a session would hand them over: endpoints in the base frame and odometry via TF.

    Scans whose beams are not all inside the TF's time span are left out (a real log starts its scans a
    little before its odometry).
    """
    tf = TfBuffer(cache_time=1e6)  # the whole log at once: lookups below need every sample
    scans = []
    for item in Replay(open_log(log_path), ["/tf", "/tf_static", "/scan"]):
        if item.topic == "/scan":
            scans.append(item.msg)
        else:
            tf.add_message(item.msg)
    out = []
    for scan in scans:
        end = scan.stamp + scan.time_increment * len(scan.ranges)
        if not (tf.can_transform("odom", base, scan.stamp) and tf.can_transform("odom", base, end)):
            continue
        ok = scan.valid_mask()
        laser_xy = np.stack(
            [scan.ranges[ok] * np.cos(scan.angles[ok]), scan.ranges[ok] * np.sin(scan.angles[ok])], axis=-1
        )
        mount = tf.lookup_pose2d(base, scan.frame_id, scan.stamp)
        odom = tf.lookup_pose2d("odom", base, scan.stamp)
        # De-skew: beam i was taken at stamp + i * time_increment; turning at 1 rad/s a 0.1 s scan is 0.1 rad
        # wide, so express every endpoint in the base frame at the stamp through the odometry at its beam time.
        beam_times = scan.stamp + scan.time_increment * np.flatnonzero(ok)
        base_at_beam = between(odom, tf.lookup_pose2d("odom", base, beam_times))
        sensor = compose(base_at_beam, mount)  # (B, 3) laser at each beam, in base at the stamp
        c, s = np.cos(sensor[:, 2]), np.sin(sensor[:, 2])
        points = np.stack(
            [
                sensor[:, 0] + c * laser_xy[:, 0] - s * laser_xy[:, 1],
                sensor[:, 1] + s * laser_xy[:, 0] + c * laser_xy[:, 1],
            ],
            axis=-1,
        )
        out.append(LoggedScan(scan.stamp, points, odom))
    return out


def run(localizer: GlobalLocalizer, scans: list[LoggedScan]) -> list[str]:
    return [localizer.add_scan(s.stamp, s.points, s.odom) for s in scans]


@pytest.fixture(scope="module")
def twin_world(tmp_path_factory):
    world = simulate2d(
        tmp_path_factory.mktemp("twin"), seed=3, duration=40.0, layout="twin_rooms", stand_still=TWIN_STAND_STILL
    )
    return world, read_scans(world.log_path)


def in_room(world, xy: np.ndarray, name: str) -> bool:
    r0, c0, r1, c1 = world.building.room(name).box
    row, col = world.grid.world_to_cell(xy)
    return bool(r0 <= row < r1 and c0 <= col < c1)


def assert_close(pose: np.ndarray, truth: np.ndarray) -> None:
    error_xy = float(np.hypot(*(pose[:2] - truth[:2])))
    error_yaw = abs(float(wrap_angle(pose[2] - truth[2])))
    assert error_xy < COMMIT_TOLERANCE[0] and error_yaw < COMMIT_TOLERANCE[1], (error_xy, error_yaw)


def test_unique_start_in_the_rooms_world_commits_within_bounds(tmp_path):
    world = simulate2d(tmp_path, seed=5, duration=20.0, layout="rooms")
    localizer = GlobalLocalizer(RelocalizationParams(), world.grid)
    localizer.start(world.start_stamp)
    statuses = []
    for scan in read_scans(world.log_path):
        statuses.append(localizer.add_scan(scan.stamp, scan.points, scan.odom))
        if statuses[-1] == "committed":
            break
    assert statuses[-1] == "committed", statuses[-1]
    assert statuses[0] == "pending: waiting for motion"
    assert localizer.committed_stamp == scan.stamp
    assert localizer.posteriors.max() >= 0.95
    assert localizer.scans_used == 1 + 3  # the search scan and bbs_verify_scans counted ones
    assert_close(localizer.committed_pose, world.truth_at(scan.stamp))
    assert 0.0 < localizer.search_time_s < 30.0


def test_twin_rooms_wait_while_standing_then_commit_to_the_right_twin(twin_world):
    world, scans = twin_world
    localizer = GlobalLocalizer(RelocalizationParams(), world.grid)
    localizer.start(world.start_stamp)
    standing = [s for s in scans if s.stamp < world.start_stamp + TWIN_STAND_STILL]
    statuses = run(localizer, standing)
    assert set(statuses) == {"pending: waiting for motion"}
    assert localizer.skipped_reasons == {"waiting for motion": len(standing) - 1}
    # Both twins are among the candidates: the truth, and the truth moved by one room (123 cells east).
    truth = world.truth_at(standing[0].stamp)
    twin_offset = np.array([123 * world.grid.resolution, 0.0, 0.0])
    for expected in (truth, truth + twin_offset):
        distance = np.hypot(*(localizer.candidates[:, :2] - expected[:2]).T)
        assert distance.min() < 0.2, (expected, localizer.candidates)
    assert localizer.committed_pose is None
    # Driving on: no commit while the robot is still inside twin_a (nothing there tells the twins apart).
    committed_at = None
    for scan in scans[len(standing) :]:
        status = localizer.add_scan(scan.stamp, scan.points, scan.odom)
        if status == "committed":
            committed_at = scan.stamp
            break
    assert committed_at is not None, localizer.status
    assert not in_room(world, world.truth_at(committed_at)[:2], "twin_a")
    assert_close(localizer.committed_pose, world.truth_at(committed_at))


def test_ambiguous_when_scans_run_out_and_no_reseed(twin_world):
    world, scans = twin_world
    params = RelocalizationParams(bbs_verify_max_scans=2)  # runs out while the robot is still in twin_a
    localizer = GlobalLocalizer(params, world.grid)
    localizer.start(world.start_stamp)
    statuses = run(localizer, scans)
    first = statuses.index("ambiguous")
    assert in_room(world, world.truth_at(scans[first].stamp)[:2], "twin_a")
    assert set(statuses[first:]) == {"ambiguous"}  # final: later, telling scans change nothing
    assert localizer.committed_pose is None
    assert localizer.scans_used == 1 + 2  # one search, two counted scans: no new search afterwards
    assert localizer.skipped_reasons["decided"] == len(scans) - first - 1
    assert len(localizer.candidates) >= 2 and localizer.posteriors.max() < 0.95
    assert "verifying 1/3" in statuses


def test_snapshot_restore_replays_bit_identically(twin_world):
    world, scans = twin_world
    localizer = GlobalLocalizer(RelocalizationParams(), world.grid)
    localizer.start(world.start_stamp)
    half = len(scans) // 2
    run(localizer, scans[:half])
    snapshot = localizer.snapshot()
    first = run(localizer, scans[half:])
    first_state = (localizer.candidates, localizer.posteriors, localizer.committed_pose)
    localizer.restore(snapshot)
    second = run(localizer, scans[half:])
    assert first == second
    for a, b in zip(first_state, (localizer.candidates, localizer.posteriors, localizer.committed_pose), strict=True):
        np.testing.assert_array_equal(a, b)
    # And a fresh localizer over the whole log lands on the same numbers: nothing depends on history or chance.
    fresh = GlobalLocalizer(RelocalizationParams(), world.grid)
    fresh.start(world.start_stamp)
    run(fresh, scans)
    np.testing.assert_array_equal(fresh.posteriors, localizer.posteriors)
    np.testing.assert_array_equal(fresh.committed_pose, localizer.committed_pose)


def test_motion_gate_counts_only_moved_scans_and_too_few_points_are_skipped(twin_world):
    world, scans = twin_world
    localizer = GlobalLocalizer(RelocalizationParams(), world.grid)
    localizer.start(0.0)
    scan = scans[0]
    assert localizer.status == "searching"
    assert localizer.add_scan(0.0, scan.points[:3], scan.odom) == "searching"
    assert localizer.skipped_reasons == {"fewer than 10 points": 1}
    assert localizer.add_scan(0.1, scan.points, scan.odom) == "pending: waiting for motion"
    # 0.29 m or 0.29 rad of odometry is not enough (gate 0.3 m / 0.3 rad); the same scan, so evidence is equal.
    assert localizer.add_scan(0.2, scan.points, compose(scan.odom, [0.29, 0.0, 0.0])) == "pending: waiting for motion"
    assert localizer.add_scan(0.3, scan.points, compose(scan.odom, [0.0, 0.0, 0.29])) == "pending: waiting for motion"
    assert localizer.skipped_reasons["waiting for motion"] == 2
    assert localizer.add_scan(0.4, scan.points, compose(scan.odom, [0.0, 0.0, 0.31])) == "verifying 1/3"
    assert localizer.scans_used == 2 and localizer.scans_skipped == 3


def test_state_carries_candidates_for_the_studio(twin_world):
    world, scans = twin_world
    localizer = GlobalLocalizer(RelocalizationParams(), world.grid)
    localizer.start(world.start_stamp)
    run(localizer, scans[:5])
    state = EstimatorState()
    localizer.fill_state(state)
    assert state.relocalization == "pending: waiting for motion"
    assert state.candidates.shape == (len(state.candidate_scores), 3) and len(state.candidate_scores) >= 2
    assert state.candidate_posteriors.sum() == pytest.approx(1.0)
    # The twins explain the same scan equally well: about half the posterior each (summed scores differ by noise).
    assert sorted(state.candidate_posteriors)[-2] > 0.3
    assert state.message == "relocalization pending: waiting for motion"
    assert state.diagnostics["reloc_scans_used"] == 1 and state.diagnostics["reloc_scans_skipped"] == 4
    assert state.diagnostics["reloc_search_s"] > 0.0


def test_prior_window_limits_the_search_and_then_needs_no_twin_to_die(twin_world):
    world, scans = twin_world
    params = RelocalizationParams(bbs_window_linear=1.0, bbs_window_angular=0.5)
    localizer = GlobalLocalizer(params, world.grid)
    truth = world.truth_at(scans[0].stamp)
    prior = truth + np.array([0.4, -0.3, 0.2])
    localizer.start(world.start_stamp, prior=prior)
    committed_at = None
    for scan in scans:
        if localizer.add_scan(scan.stamp, scan.points, scan.odom) == "committed":
            committed_at = scan.stamp
            break
    search = localizer.last_search
    assert np.abs(search.poses[:, :2] - prior[:2]).max() <= 1.0 + 1e-9
    assert np.abs(wrap_angle(search.poses[:, 2] - prior[2])).max() <= 0.5 + search.angular_step
    # One room in the window: committed after bbs_verify_scans counted scans, still inside twin_a.
    assert committed_at is not None and localizer.scans_used == 1 + 3
    assert in_room(world, world.truth_at(committed_at)[:2], "twin_a")
    assert_close(localizer.committed_pose, world.truth_at(committed_at))


def test_real_turtlebot_log_is_found_in_its_map_with_no_prior(shared_data):
    """Olin TurtleBot 4: README says odom is aligned with mac_1st_floor_9_23 (91 % of endpoints within 0.1 m of
    an occupied cell at the odom pose), so the first odom pose is the reference; 0.2 m / 0.05 rad as the brief."""
    folder = shared_data / "olin-mac-turtlebot4"
    grid = load_map_yaml(folder / "mac_1st_floor_9_23.yaml")
    scans = read_scans(folder / "macfirst_floor_take_2.mcap")
    localizer = GlobalLocalizer(RelocalizationParams(), grid)
    localizer.start(scans[0].stamp)
    assert localizer.add_scan(scans[0].stamp, scans[0].points, scans[0].odom) == "pending: waiting for motion"
    assert_close(localizer.candidates[0], scans[0].odom)  # the lidar's +pi/2 mount came through TF
    assert localizer.scores[0] > 0.9
    # The building has no twin: the runner-up (if any) is far below the best.
    assert len(localizer.scores) == 1 or localizer.scores[1] < 0.9 * localizer.scores[0]


def drifted(scans: list[LoggedScan], scale: float, yaw_per_m: float) -> list[LoggedScan]:
    """The same scans with odometry that overstates distance by `scale` and turns `yaw_per_m` rad per metre."""
    out, pose = [], scans[0].odom.copy()
    for before, scan in zip([scans[0], *scans[:-1]], scans, strict=True):
        step = between(before.odom, scan.odom)
        distance = np.hypot(step[0], step[1])
        pose = compose(pose, [step[0] * scale, step[1] * scale, step[2] + yaw_per_m * distance])
        out.append(LoggedScan(scan.stamp, scan.points, pose.copy()))
    return out


def first_decision(localizer: GlobalLocalizer, scans: list[LoggedScan]) -> tuple[str, float]:
    for scan in scans:
        status = localizer.add_scan(scan.stamp, scan.points, scan.odom)
        if status in ("committed", "ambiguous"):
            return status, scan.stamp
    return localizer.status, scans[-1].stamp


def test_small_rematch_keeps_the_right_twin_alive_under_odometry_drift(twin_world):
    world, scans = twin_world
    bad_odometry = drifted(scans, scale=1.08, yaw_per_m=0.05)  # 8 % and 3 deg/m: a poorly calibrated base
    with_rematch = GlobalLocalizer(RelocalizationParams(), world.grid)
    status, stamp = first_decision(with_rematch, bad_odometry)
    assert status == "committed"
    assert_close(with_rematch.committed_pose, world.truth_at(stamp))
    # Without it the hypotheses slide off the walls: the best one stops fitting and nothing is committed.
    no_rematch = GlobalLocalizer(
        RelocalizationParams(bbs_verify_window_linear=0.0, bbs_verify_window_angular=0.0), world.grid
    )
    assert first_decision(no_rematch, bad_odometry)[0] == "ambiguous"

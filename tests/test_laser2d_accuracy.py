"""laser2d end to end on seeded simulated drives, with the issue's bounds (never loosened here):

- tracking from /initialpose: after 10 s every update within 0.15 m and 0.05 rad of the truth, mean
  position error over the run <= 0.05 m;
- a 7 s gap in the scans: the pose keeps coming from odometry during the gap and is back within 0.15 m no
  later than 15 s after the gap;
- standing still after /initialpose: only the forced first update, and the weights are left alone (ESS).

The truth is the simulator's own 300 Hz trajectory (`SimWorld.truth_at`), not the /ground_truth topic, so
these numbers do not depend on the evaluation code they would otherwise be checking. Parameters are
laser2d's defaults: nav2_amcl's except where README "Differences from nav2_amcl" says (likelihood_field_prob, the
alphas, sigma_hit, max_beams, and the deskew_scan and field_from_surfaces additions); the bounds are for the
backend as shipped.
"""

from __future__ import annotations

import numpy as np
from sim_fixtures import make_sim_world

from prism_loc.evaluation.metrics import converged_at
from prism_loc.evaluation.reference import pose_errors
from prism_loc.geometry import wrap_angle
from prism_loc.replay.session import Session

SETTLE = 10.0  # s after the start
MAX_POSITION_ERROR = 0.15  # m, after SETTLE
MAX_YAW_ERROR = 0.05  # rad, after SETTLE
MAX_MEAN_POSITION_ERROR = 0.05  # m, whole run
GAP = (20.0, 7.0)  # s after the start, length
MAX_RECONVERGENCE = 15.0  # s after the gap ends


def _run(world) -> tuple[Session, np.ndarray, np.ndarray, np.ndarray]:
    """The session after the whole log, update times (s from the start), position and signed yaw errors."""
    session = Session(world.log_path, grid=world.grid)
    session.run_to_end()
    updates = session.update_arrays()
    truth = world.truth_at(updates.stamp)
    position, _ = pose_errors(updates.pose, truth)
    return session, updates.stamp - world.start_stamp, position, wrap_angle(updates.pose[:, 2] - truth[:, 2])


def _yaw_rate(world, stamps: np.ndarray) -> np.ndarray:
    dt = 0.01  # s, central difference on the 300 Hz truth
    ahead, behind = world.truth_at(stamps + dt), world.truth_at(stamps - dt)
    return wrap_angle(ahead[:, 2] - behind[:, 2]) / (2 * dt)


def test_tracking_from_the_initial_pose(tmp_path_factory):
    world = make_sim_world(tmp_path_factory, seed=0, duration=60.0)
    _, t, position, signed_yaw = _run(world)
    yaw = np.abs(signed_yaw)
    settled = t >= SETTLE
    assert np.count_nonzero(settled) > 50  # the gate (0.25 m, 0.2 rad) passes about twice a second here
    worst = int(np.argmax(np.where(settled, yaw, 0.0)))
    # A scan takes 0.1 s and the simulator casts each beam from the pose at its own time. Scoring all beams from
    # the pose at the first (nav2_amcl, deskew_scan=false) lands the fit near the mid-scan heading, 0.05 s * turn
    # rate away; deskew_scan (the default) moves each beam back to the stamp's pose. The slope of the yaw error
    # against the turn rate, printed, shows what is left of it (about 0 s with deskewing).
    rate = _yaw_rate(world, world.start_stamp + t)
    slope = np.polyfit(rate[settled], signed_yaw[settled], 1)[0]
    report = (
        f"{len(t)} updates; mean position error {position.mean():.4f} m; after {SETTLE:g} s: max position "
        f"error {position[settled].max():.4f} m, max yaw error {yaw[settled].max():.4f} rad at t={t[worst]:.1f} s "
        f"(turn rate there {rate[worst]:+.2f} rad/s; yaw error vs turn rate: slope {slope:.3f} s, "
        f"correlation {np.corrcoef(rate[settled], signed_yaw[settled])[0, 1]:.2f})"
    )
    print(report)
    assert position.mean() <= MAX_MEAN_POSITION_ERROR, report
    assert position[settled].max() <= MAX_POSITION_ERROR, report
    assert yaw[settled].max() <= MAX_YAW_ERROR, report


def test_scan_gap_keeps_publishing_and_reconverges(tmp_path_factory):
    world = make_sim_world(tmp_path_factory, seed=0, duration=50.0, scan_gap=GAP)
    session, t, position, _ = _run(world)
    gap_start, gap_end = GAP[0], GAP[0] + GAP[1]
    assert not np.any((t > gap_start) & (t < gap_end))  # no update without scans
    # During the gap the published pose is the last map -> odom (+) odometry: finite, and it moves with the robot.
    probe = world.start_stamp + np.arange(gap_start + 0.1, gap_end, 0.1)
    during = np.array([session.pose_at(s) for s in probe])
    truth = world.truth_at(probe)
    assert np.all(np.isfinite(during))
    travelled = np.sum(np.hypot(*np.diff(truth[:, :2], axis=0).T))  # path length, m
    moved = np.sum(np.hypot(*np.diff(during[:, :2], axis=0).T))
    drift = np.hypot(*(during[:, :2] - truth[:, :2]).T)
    after = t >= gap_end
    back = converged_at(t[after], position[after], MAX_POSITION_ERROR)
    reconvergence = None if back is None else back - gap_end
    report = (
        f"gap {gap_start:g}-{gap_end:g} s: truth moved {travelled:.2f} m, pose_at moved {moved:.2f} m, "
        f"pose_at error in the gap max {drift.max():.3f} m; first update after the gap at "
        f"{t[after][0]:.1f} s with error {position[after][0]:.3f} m; re-convergence (within "
        f"{MAX_POSITION_ERROR} m from then on) {reconvergence if reconvergence is None else round(reconvergence, 2)} s"
    )
    print(report)
    assert travelled > 0.5, report  # the robot drives through the gap in this world (about 1 m)
    assert abs(moved - travelled) < 0.05 * travelled, report  # odometry's scale drift is 1-3 % of distance
    assert reconvergence is not None and reconvergence <= MAX_RECONVERGENCE, report


def test_standing_still_updates_once_and_keeps_the_weights(tmp_path_factory):
    still = 8.0  # s at the start without any motion (the encoders do not tick)
    world = make_sim_world(tmp_path_factory, seed=0, duration=15.0, stand_still=still)
    session = Session(world.log_path, grid=world.grid)
    session.run_until(world.initial_pose_stamp + 0.15)  # the first scan after /initialpose: 10 Hz, within 0.1 s
    first = session.estimator.state()
    session.run_until(world.start_stamp + still - 0.05)
    end = session.estimator.state()
    updates = session.update_arrays()
    scans = np.count_nonzero(
        (world.scan_stamps >= world.initial_pose_stamp) & (world.scan_stamps < world.start_stamp + still - 0.05)
    )

    def ess(weights: np.ndarray) -> float:
        return float(1.0 / np.sum(weights**2))  # effective sample size of normalised weights (Kong, Liu and Wong 1994)

    report = (
        f"{scans} scans while standing, {len(updates)} update(s); ESS of the forced update before resampling "
        f"{updates.ess[0]:.1f} of {updates.particle_count[0]} particles; ESS of the weights held after it "
        f"{ess(first.weights):.1f}, at the end of standing {ess(end.weights):.1f}; distinct particles "
        f"{len(np.unique(first.particles, axis=0))} -> {len(np.unique(end.particles, axis=0))}"
    )
    print(report)
    assert scans >= 70, report
    assert len(updates) == 1, report  # the forced first update after /initialpose, and no other
    # Nothing reweighted or resampled the particles since: a filter that updated on each of these identical
    # scans would multiply the same likelihood in 70 times, and resampling without motion noise would leave
    # a handful of distinct particles (the depletion the update gate exists to prevent).
    np.testing.assert_array_equal(end.particles, first.particles, err_msg=report)
    np.testing.assert_array_equal(end.weights, first.weights, err_msg=report)
    assert ess(end.weights) == ess(first.weights), report

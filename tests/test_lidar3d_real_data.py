"""lidar3d on real scans recorded by others (../shared/data, see its README): PointCloud2 alone against a .pcd map.

1. balm-handheld-os0: 24 handheld scans at 2 Hz (already deskewed, no per-point times, no TF: the cloud's frame
   `body` is taken as base_link), roll to -20 deg, turns of up to 36 deg between scans, a map built from the
   recording's other scans, FAST-LIO2 reference poses. Seeded 6-DoF at the first reference pose through the
   parameters (so the first scan is registered too), every scan within 0.10 m / 0.5 deg of the reference: the
   data's README puts the reference's own error at a median 2.2 cm / 0.19 deg, at most 4.2 cm / 0.39 deg, so
   "errors above ~10 cm / 0.5 deg are real". Measured: at most 0.043 m / 0.13 deg.
2. ouster-os1-128: 3 scans 0.25 m apart (2.5 m/s) with per-point times. Its map and reference come from Ouster's
   pipeline, which places a sweep at its middle (the scans deskewed there, kiss_icp's mid_pose_timestamp), while
   lidar3d reports the pose at the stamp, the sweep's first column: 0.125 m behind at this speed. The check is
   therefore at the sweep's middle: the estimate moved there by its own twist over `sweep_middle` (the first
   scan has no velocity yet, is not deskewed, and its registration already is the sweep's middle). Within 0.05 m,
   the brief's bound (the scans placed at the reference lie a median 0.02-0.04 m from the map, the README says).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prism_loc.evaluation.pose3d import rotation_angle
from prism_loc.evaluation.tum import read_tum
from prism_loc.geometry import rpy_from_quaternion
from prism_loc.lidar3d.motion import se3_matrix
from prism_loc.ndt.euler import pose_matrix
from prism_loc.replay.open_session import open_session

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BALM = DATA / "balm-handheld-os0"
OUSTER = DATA / "ouster-os1-128"


def _needs(folder: Path) -> None:
    if not (folder / "scans.mcap").exists():
        pytest.skip(f"{folder} is absent (../shared/data: public sample data, not in the repository)")


def _seeded_at_first_reference(folder: Path):
    """A lidar3d session over the folder's scans, seeded through the parameters at reference.tum's first pose."""
    reference = read_tum(folder / "reference.tum")
    rpy = rpy_from_quaternion(reference.quaternions[0])
    values = [float(v) for v in (*reference.positions[0], *rpy)]
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    overrides = ["set_initial_pose=true", *(f"initial_pose_{n}={v!r}" for n, v in zip(names, values, strict=True))]
    session = open_session(folder / "scans.mcap", map_path=folder / "map.pcd", backend="lidar3d", overrides=overrides)
    return session, reference


def _run(session):
    """(updates, state after each) over the whole log."""
    updates, states = [], []
    while (step := session.step()) is not None:
        if step.update is not None:
            updates.append(step.update)
            states.append(session.estimator.state())
    return updates, states


def test_balm_handheld_every_scan_within_10_cm_and_half_a_degree_of_fast_lio2():
    _needs(BALM)
    session, reference = _seeded_at_first_reference(BALM)
    assert session.odometry.topic is None and session.odometry.parent is None  # PointCloud2 only
    updates, states = _run(session)
    assert len(updates) == len(reference) == 24  # every scan registered and accepted
    stamps = np.array([u.stamp for u in updates])
    np.testing.assert_allclose(stamps, reference.stamps, atol=1e-6)  # the reference is at the scans' stamps
    position_error = np.linalg.norm(np.array([u.position for u in updates]) - reference.positions, axis=1)
    rotation_error = np.degrees(rotation_angle(reference.quaternions, np.array([u.orientation for u in updates])))
    assert position_error.max() < 0.10, position_error.round(3)
    assert rotation_error.max() < 0.5, rotation_error.round(3)
    assert all(s.level == "OK" for s in states)
    diagnostics = session.diagnostics()
    assert diagnostics.level == "OK", diagnostics.message


def test_ouster_three_scans_within_5_cm_at_the_sweeps_middle():
    _needs(OUSTER)
    session, reference = _seeded_at_first_reference(OUSTER)
    updates, states = _run(session)
    assert len(updates) == 3
    for k, (update, state) in enumerate(zip(updates, states, strict=True)):
        pose = pose_matrix(np.array([*update.position, *rpy_from_quaternion(update.orientation)]))
        deskewed = state.diagnostics["deskewed"] == 1.0
        assert deskewed == (k == 2)  # a velocity needs two accepted scans: the third is the first deskewed
        middle = pose if state.twist is None else pose @ se3_matrix(state.twist * state.diagnostics["sweep_middle"])
        error = np.linalg.norm(middle[:3, 3] - reference.positions[k])
        assert error < 0.05, (k, error)
    # the stamp's pose is 2.5 m/s x 0.05 s behind the middle once the velocity is known: what the check accounts for
    assert np.linalg.norm(states[-1].twist[:3]) == pytest.approx(2.5, abs=0.3)

"""What fusion3d records over time (`state().series`, for the studio's plots; `Record` itself in
test_history_record.py), on the jump world of `test_fusion3d_simulate3d` (seed 1: 25 s, GNSS out from 8 s for
8 s, 2.5 m east for 1 s from 19 s, NDT every 0.1 s): one row per gated fix and per registration, the jumped fixes
far beyond the gate line and counted rejected, the biases and the seconds since each correction sampled every
SAMPLE_PERIOD_S, the fixes' track, and all of it the same bytes after a seek back and a replay.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from prism_loc.fusion3d.corrections import CORRECTION_COLUMNS, GNSS_MARKERS, SAMPLE_PERIOD_S

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from test_fusion3d_simulate3d import DATUM, JUMP, MODES, OUTAGE, worlds  # noqa: E402, F401

from prism_loc.replay.open_session import open_session  # noqa: E402

SEED = 1


def _tables(state) -> dict[str, np.ndarray]:
    return {kind: record.table() for kind, record in state.series.items()}


def test_one_row_per_fix_and_registration_and_the_jump_beyond_the_gate_line(worlds):  # noqa: F811
    world, session, trajectory, _, truth = worlds(SEED)
    state = session.state()
    d = state.diagnostics
    gnss, ndt = (state.series[k].arrays() for k in ("gnss", "ndt"))
    # every fix that reached the gate (fused, ungated ones included, or rejected), every registration
    assert len(gnss["stamp"]) == d["gnss_fused"] + d["gnss_rejected"] > 80  # 25 s - 8 s outage at 5 Hz, less the start
    assert len(ndt["stamp"]) == d["ndt_registrations"] > 230
    assert np.all(np.diff(gnss["stamp"]) > 0) and np.all(np.diff(ndt["stamp"]) > 0)
    # the gate line: chi2.ppf(gate_probability 0.999, dof) for 3 (a position) and 6 (a pose)
    np.testing.assert_allclose(gnss["threshold"], chi2.ppf(0.999, 3))
    gated = np.isfinite(ndt["mahalanobis_squared"])
    np.testing.assert_allclose(ndt["threshold"][gated], chi2.ppf(0.999, 6))
    assert np.all(gnss["dof"] == 3) and np.all(ndt["dof"][gated] == 6)
    # refused before the gate (not converged, low score): NaN, not accepted
    refused = d["ndt_not_converged"] + d["ndt_low_score"]
    assert np.count_nonzero(~gated) == refused and not np.any(ndt["accepted"][~gated])

    rejected = gnss["accepted"] == 0.0
    assert np.count_nonzero(rejected) == d["gnss_rejected_total"] >= 5
    t = gnss["stamp"] - session.start
    jumped = (t >= JUMP[0]) & (t < JUMP[0] + 1.0)
    assert np.count_nonzero(jumped) == 5 and np.all(rejected[jumped])
    # 2.5 m against an innovation std of a few cm (2 cm RTK noise + the filter's ~1 cm): d^2 ~ (2.5 / 0.03)^2 ~ 7000,
    # far above the line (16.3); a 100x margin leaves room for a larger innovation covariance
    assert np.all(gnss["mahalanobis_squared"][jumped] > 100.0 * gnss["threshold"][jumped])
    assert np.all(gnss["mahalanobis_squared"][~rejected] <= gnss["threshold"][~rejected])
    assert not np.any(gnss["forced"]) and d["gnss_lockout_resets"] == 0
    # the jumped fixes are where the receiver said: 2.5 m east of the track
    assert np.all(gnss["x"][jumped] > np.interp(gnss["stamp"][jumped], trajectory.stamp, truth[:, 0]) + 2.0)
    # NDT: rejections counted as in the diagnostics
    assert np.count_nonzero(gated & (ndt["accepted"] == 0.0)) == d["ndt_rejected_total"]
    # no fix in the outage
    assert not np.any((t >= OUTAGE[0]) & (t < OUTAGE[0] + OUTAGE[1]))


def test_the_filter_series_samples_biases_and_seconds_since_each_correction(worlds):  # noqa: F811
    world, session, _, _, _ = worlds(SEED)
    state = session.state()
    f = state.series["filter"].arrays()
    steps = np.diff(f["stamp"])
    # one row every SAMPLE_PERIOD_S of filter time, on the first IMU sample (200 Hz) at or after it; stamps near
    # 1.7e9 s carry float64's 2.4e-7 s step
    assert np.all(steps >= SAMPLE_PERIOD_S - 1e-6) and np.all(steps <= SAMPLE_PERIOD_S + 1.0 / 200 + 1e-6)
    assert len(f["stamp"]) >= (session.end - session.start - 2.0) / (SAMPLE_PERIOD_S + 1.0 / 200)
    t = f["stamp"] - session.start
    # the sawtooth's envelope: steady, the period of the corrections (fixes every 0.2 s, registrations every 0.1 s)
    since_gnss, since_ndt = f["seconds_since_gnss_correction"], f["seconds_since_ndt_correction"]
    assert np.median(since_gnss[t > 1.0]) == pytest.approx(0.2, abs=0.006)  # +- an IMU sample
    assert np.median(since_ndt[t > 1.0]) == pytest.approx(0.1, abs=0.006)
    # the 8 s outage: it climbs to the 8.2 s gap the first fix after it closes (held until the next one, 0.2 s
    # later), while NDT keeps correcting every 0.1 s
    outage = (t >= OUTAGE[0]) & (t < OUTAGE[0] + OUTAGE[1] + 0.5)
    assert np.all(np.diff(since_gnss[(t >= OUTAGE[0] + 0.3) & (t < OUTAGE[0] + OUTAGE[1])]) > 0)
    assert 7.9 <= since_gnss[outage].max() <= 8.5
    assert since_gnss[~outage].max() <= 1.5  # 0.2 s between fixes; 1.2 s over the five jumped ones
    assert since_ndt.max() <= 0.45  # a registration every 0.1 s, a few refused
    # the biases are the filter's (the last row is the state's within a sample period)
    last = np.array([f[f"accel_bias_{a}"][-1] for a in "xyz"])
    assert np.linalg.norm(last) == pytest.approx(state.diagnostics["accel_bias_norm"], abs=1e-3)
    gyro = np.array([f[f"gyro_bias_{a}"][-1] for a in "xyz"])
    assert np.linalg.norm(gyro) == pytest.approx(state.diagnostics["gyro_bias_norm"], abs=1e-4)


def test_the_fixes_are_drawn_as_a_track_through_every_recorded_fix_and_recent_markers(worlds):  # noqa: F811
    world, session, _, _, _ = worlds(SEED)
    state = session.state()
    gnss = state.series["gnss"].table()
    positions = gnss[:, len(CORRECTION_COLUMNS) :]
    np.testing.assert_array_equal(state.drawables["track"]["points"], positions)
    markers = state.drawables["markers"]
    np.testing.assert_array_equal(markers["points"], positions[-GNSS_MARKERS:])
    np.testing.assert_array_equal(markers["values"], gnss[-GNSS_MARKERS:, CORRECTION_COLUMNS.index("accepted")])


def test_the_series_are_the_same_bytes_after_a_seek_back_and_a_replay(worlds):  # noqa: F811
    world, reference, _, _, _ = worlds(SEED)
    expected = _tables(reference.state())
    session = open_session(world.log_path, map_path=world.map_path, backend="fusion3d", overrides=[*DATUM, *MODES[1]])
    session.run_until(session.start + JUMP[0] + 2.0)  # past the jump
    session.seek(session.start + 10.0)  # back into the outage: a snapshot restored, replayed to 10 s
    mid = _tables(session.state())
    for kind, table in mid.items():
        assert 0 < len(table) < len(expected[kind])
        assert table.tobytes() == expected[kind][: len(table)].tobytes(), kind
        assert np.all(table[:, 0] <= session.time + 1e-9)
    session.run_to_end()
    for kind, table in _tables(session.state()).items():
        assert table.tobytes() == expected[kind].tobytes(), kind

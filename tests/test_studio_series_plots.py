"""The diagnostics panel's plots over time, without a browser: the arrays each uPlot handle is sent.

Hand-built series give golden numbers for the innovation plot; the 3D sample replayed with fusion3d gives its four
plots (innovations, accelerometer and gyro bias, time since each correction) and no ESS plot; a laser2d session
keeps exactly its ESS, update-time and error plots and shows none of the fusion ones.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import viser
from scipy.stats import chi2
from sim_fixtures import sim_world  # noqa: F401

from app.studio.capture import FixedReplay, capture_frame
from app.studio.diagnostics_panel import DiagnosticsPanel, decimate, from_first_complete_row
from app.studio.robot_layers import Z_PATHS, TrajectoryLayer
from app.studio.series_plots import GYRO_SCALE, bias_data, innovation_data, since_data
from prism_loc.evaluation.history import Record
from prism_loc.fusion3d.corrections import CORRECTION_COLUMNS, GNSS_COLUMNS, SAMPLE_COLUMNS
from prism_loc.replay.open_session import open_session

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"


def _record(columns, rows) -> Record:
    record = Record(columns, capacity=64, chunk=4)
    for row in rows:
        record.append(*row)
    return record


def test_innovations_are_normalised_per_dof_with_each_sources_gate_held_and_the_rejected_apart():
    nan = np.nan
    # stamp, d^2, threshold, dof, accepted, forced (, x y z): GNSS at 10.0 and 10.4 (rejected), NDT at 10.2 and at
    # 10.3 refused before the gate (NaN), so not drawn
    gnss = _record(GNSS_COLUMNS, [(10.0, 3.0, 16.0, 3, 1, 0, 0, 0, 0), (10.4, 300.0, 16.0, 3, 0, 0, 2.5, 0, 0)])
    ndt = _record(CORRECTION_COLUMNS, [(10.2, 1.5, 24.0, 6, 1, 0), (10.3, nan, nan, nan, 0, 0)])
    t, g_nis, g_gate, n_nis, n_gate, rejected = innovation_data({"gnss": gnss, "ndt": ndt}, start=10.0)
    np.testing.assert_allclose(t, [0.0, 0.2, 0.4])
    np.testing.assert_array_equal(g_nis, [1.0, nan, 100.0])  # 3 / 3, 300 / 3
    np.testing.assert_array_equal(g_gate, [16.0 / 3, 16.0 / 3, 16.0 / 3])  # held from the first fix on
    np.testing.assert_array_equal(n_nis, [nan, 0.25, nan])  # 1.5 / 6
    np.testing.assert_array_equal(n_gate, [4.0, 4.0, 4.0])  # the first one's before the first registration
    np.testing.assert_array_equal(rejected, [nan, nan, 100.0])
    assert innovation_data({"gnss": _record(GNSS_COLUMNS, [(1.0, 1, 16, 3, 1, 0, 0, 0, 0)])}, 0.0) is None
    assert innovation_data({}, 0.0) is None


def test_seconds_since_a_source_that_never_corrected_are_not_drawn():
    # IMU + GNSS without a map: no NDT row, so its seconds since count from the start and would dwarf the GNSS line
    gnss = _record(GNSS_COLUMNS, [(1.0, 1.0, 16.0, 3, 1, 0, 0, 0, 0)])
    samples = _record(SAMPLE_COLUMNS, [(1.0, *[0.0] * 6, 0.2, 30.0), (1.1, *[0.0] * 6, 0.2, 30.1)])
    t, since_gnss, since_ndt = since_data(
        {"gnss": gnss, "ndt": _record(CORRECTION_COLUMNS, []), "filter": samples}, 1.0
    )
    np.testing.assert_allclose(t, [0.0, 0.1])
    np.testing.assert_array_equal(since_gnss, [0.2, 0.2])
    assert np.all(np.isnan(since_ndt))


def test_decimation_keeps_every_rejected_correction():
    n = 5000
    rejected = np.full(n, np.nan)
    rejected[1234] = 50.0  # not on the even grid of 1500 rows
    arrays = (np.arange(n, dtype=float), rejected)
    t, kept = decimate(arrays, limit=1500, keep=np.isfinite(rejected))
    assert 1234.0 in t and np.count_nonzero(np.isfinite(kept)) == 1 and len(t) == 1501
    assert len(decimate(arrays, limit=1500)[0]) == 1500  # unchanged without `keep`


def test_a_linear_plot_starts_at_its_first_complete_row():
    # viser 1.1.1's uPlot draws nothing on a linear axis whose series starts with NaN: errors before the reference
    nan = np.nan
    t, position, yaw = from_first_complete_row((np.arange(5.0), np.array([nan, nan, 1, nan, 2]), np.arange(5.0)))
    np.testing.assert_array_equal(t, [2, 3, 4])
    np.testing.assert_array_equal(position, [1, nan, 2])  # a NaN after the start is a gap, drawn as one
    assert from_first_complete_row((np.arange(2.0), np.full(2, nan))) is None


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def _panel(server) -> DiagnosticsPanel:
    return DiagnosticsPanel(SimpleNamespace(server=server, show_error=lambda message: None))


def _show(panel: DiagnosticsPanel, frame) -> None:
    panel._last_plot, panel._plotted_len = -np.inf, ()  # the 2 Hz refresh, due now, as if something was new
    panel.update(frame)


@pytest.fixture(scope="module")
def fusion_frame():
    """The 3D sample replayed to its end with fusion3d (the sample's datum), captured as the studio does."""
    session = open_session(SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd", backend="fusion3d",
                           params_path=SAMPLE3D / "fusion3d.yaml")  # fmt: skip
    session.run_to_end()
    return capture_frame(session, FixedReplay())


def test_a_fusion3d_session_gets_its_four_plots_and_no_ess_plot(server, fusion_frame):
    panel = _panel(server)
    _show(panel, fusion_frame)
    plots = panel.series_plots
    assert all(plot.visible for plot in plots.plots)
    assert not panel.ess_plot.visible and panel.time_plot.visible
    series, start = fusion_frame.state.series, fusion_frame.start
    gnss, ndt, f = (series[k].arrays() for k in ("gnss", "ndt", "filter"))
    data = plots.innovation_plot.data
    assert len(data) == 6 and len(data[0]) == len(np.union1d(gnss["stamp"], ndt["stamp"]))
    assert np.count_nonzero(np.isfinite(data[1])) == len(gnss["stamp"]) == 71  # 5 Hz from the start, 15 s
    assert np.count_nonzero(np.isfinite(data[3])) == np.count_nonzero(np.isfinite(ndt["mahalanobis_squared"]))
    # the gate lines: chi2.ppf(0.999, dof) / dof, all along
    np.testing.assert_allclose(data[2], chi2.ppf(0.999, 3) / 3)
    np.testing.assert_allclose(data[4], chi2.ppf(0.999, 6) / 6)
    rejected = data[5][np.isfinite(data[5])]
    assert len(rejected) == fusion_frame.state.diagnostics["ndt_rejected_total"] + 0  # no GNSS rejected here
    assert np.all(rejected > chi2.ppf(0.999, 6) / 6)
    t, ax, ay, az = plots.accel_plot.data
    np.testing.assert_allclose(t, f["stamp"] - start)
    np.testing.assert_array_equal(az, f["accel_bias_z"])
    np.testing.assert_allclose(plots.gyro_plot.data[3], f["gyro_bias_z"] * GYRO_SCALE)
    _, since_gnss, since_ndt = plots.since_plot.data
    # the peaks of the sawtooth of fixes every 0.2 s and registrations every 0.1 s (one NDT rejected: 0.2 s)
    steady = t > 1.0  # after the start
    assert np.median(since_gnss[steady]) == pytest.approx(0.2, abs=0.006)  # 0.2 s, +-1 IMU sample
    assert np.median(since_ndt[steady]) == pytest.approx(0.1, abs=0.006)
    assert since_gnss.max() <= 0.21 and since_ndt.max() <= 0.21
    assert bias_data(series, start) is not None and since_data(series, start) is not None


def test_a_laser2d_session_keeps_its_plots_and_gets_none_of_the_fusion_ones(server, sim_world):  # noqa: F811
    session = open_session(sim_world.log_path, map_path=sim_world.map_yaml)
    session.run_until(session.start + 8.0)
    frame = capture_frame(session, FixedReplay())
    assert frame.state.series == {}
    panel = _panel(server)
    _show(panel, frame)
    assert not any(plot.visible for plot in panel.series_plots.plots)
    assert panel.ess_plot.visible and panel.time_plot.visible and panel.error_plot.visible
    h = frame.history
    assert np.all(np.isfinite(panel.error_plot.data[1])) and len(panel.error_plot.data[0]) == len(h["t"])
    t = h["t"] - frame.start
    expected = ((panel.ess_plot, (t, h["ess"], h["particle_count"])), (panel.time_plot, (t, h["update_ms"])))
    for plot, arrays in expected:
        assert len(plot.data) == len(arrays)
        for sent, wanted in zip(plot.data, arrays, strict=True):
            np.testing.assert_array_equal(sent, wanted)
    # a reference that starts 2 s in: the error plot starts at the first update inside it (not at NaN, blank)
    late = frame.reference_path[frame.reference_path[:, 0] >= frame.start + 2.0]
    _show(panel, dataclasses.replace(frame, reference_path=late))
    sent = panel.error_plot.data
    assert panel.error_plot.visible and sent[0][0] >= 2.0 and np.isfinite(sent[1][0]) and len(sent[0]) < len(t)
    # paused (no new update), another reference chosen in the page: the next refresh redraws the error plot
    panel._last_plot = -np.inf
    panel.update(frame)
    assert len(panel.error_plot.data[0]) == len(t) and panel.error_plot.data[0][0] < 2.0


def test_a_restart_hides_the_fusion_plots_until_two_rows_again(server, fusion_frame):
    panel = _panel(server)
    _show(panel, fusion_frame)
    one = {
        "gnss": _record(GNSS_COLUMNS, [(1.0, 1.0, 16.0, 3, 1, 0, 0, 0, 0)]),
        "filter": _record(SAMPLE_COLUMNS, [(1.0, *([0.0] * 8))]),
    }
    restarted = dataclasses.replace(fusion_frame, state=dataclasses.replace(fusion_frame.state, series=one), history={})
    _show(panel, restarted)
    assert not any(plot.visible for plot in panel.series_plots.plots)


def test_the_fixes_track_is_drawn_with_the_trajectories_and_nothing_of_it_for_laser2d(server, fusion_frame, sim_world):  # noqa: F811
    layer = TrajectoryLayer(server)
    layer.update(fusion_frame)
    points = fusion_frame.state.drawables["track"]["points"]  # every fix: 71 on the sample
    segments = layer._handles["track"].points
    assert segments.shape == (len(points) - 1, 2, 3) == (70, 2, 3)
    np.testing.assert_allclose(segments[:, 0, :2], points[:-1, :2], atol=1e-5)  # float32
    np.testing.assert_allclose(segments[:, :, 2], Z_PATHS - 0.005)  # under the other paths, on the ground
    session = open_session(sim_world.log_path, map_path=sim_world.map_yaml)
    session.run_until(session.start + 3.0)
    layer.update(capture_frame(session, FixedReplay()))
    assert "track" not in layer._handles and "estimate" in layer._handles

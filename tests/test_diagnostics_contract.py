"""The seed's diagnostics contract (issue 10): one test per level rule, each on a log made to trigger it.

Worlds are simulate2d drives built once per session (sim_fixtures); the TF-less and zero-stamped logs are one
rewrite of the base world through Ros2McapWriter. Every status is read on the log's clock, at the per-second
ticks the Session records (`diagnostic_timeline`) or at an explicit `now`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from sim_fixtures import make_sim_world

from app.studio.replay_panel import jump_targets, strip_cells
from prism_loc.backend import EstimatorState
from prism_loc.diagnostics import (
    STATUS_NAME,
    VALUE_KEYS,
    DiagnosticsParams,
    SessionView,
    diagnose,
    load_diagnostics_params,
    segments,
)
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.messages import LaserScan
from prism_loc.params import spec
from prism_loc.replay.session import Session

BASE = {"duration": 8.0}
ZERO_STAMPED = (20, 21, 22)  # indices of the /scan messages rewritten with stamp 0


def statuses(session: Session) -> list:
    """(tick s from the start, status) for every tick of a replay to the end."""
    session.run_to_end()
    timeline = session._diagnostic_ticks
    session.diagnostic_timeline()
    return [(timeline.time_of(k) - session.start, timeline.ticks[k]) for k in sorted(timeline.ticks)]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return make_sim_world(tmp_path_factory, **BASE)


@pytest.fixture(scope="module")
def rewritten(base, tmp_path_factory):
    """The base log twice: without /tf_static, and with scans ZERO_STAMPED at stamp 0 (one read, two writes)."""
    folder = tmp_path_factory.mktemp("rewritten")
    no_tf, zero = folder / "no_tf_static.mcap", folder / "zero_stamps.mcap"
    scans = 0
    with open_log(base.log_path) as reader, Ros2McapWriter(no_tf) as a, Ros2McapWriter(zero) as b:
        for item in reader.messages():
            if item.topic != "/tf_static":
                a.write(item.topic, item.msg, item.log_time)
            msg = item.msg
            if isinstance(msg, LaserScan):
                msg = dataclasses.replace(msg, stamp=0.0) if scans in ZERO_STAMPED else msg
                scans += 1
            b.write(item.topic, msg, item.log_time)
    return {"no_tf": no_tf, "zero": zero}


def session_on(world, log=None, **kwargs) -> Session:
    return Session(log or world.log_path, grid=load_map_yaml(world.map_yaml), **kwargs)


def test_a_tracking_drive_is_ok_with_every_value_of_the_contract(base):
    ticks = statuses(session_on(base))
    assert [s.level for _, s in ticks[1:]] == ["OK"] * (len(ticks) - 1), [(t, s.message) for t, s in ticks]
    last = ticks[-1][1]
    assert last.name == STATUS_NAME and tuple(last.values) == VALUE_KEYS
    assert last.message == "tracking"
    # 10 Hz scans (the sim's LidarModel scan_time 0.1 s), each updating the moving robot's filter
    assert float(last.values["input_rate_hz"]) == pytest.approx(10.0, rel=0.02)
    assert float(last.values["seconds_since_last_input"]) <= 0.1 + 1e-6
    assert int(last.values["particles"]) > 0 and float(last.values["n_eff"]) > 0.0
    assert last.values["relocalization"] == "inactive"


def test_scans_stopped_for_longer_than_the_input_timeout_is_an_error(tmp_path_factory):
    world = make_sim_world(tmp_path_factory, duration=12.0, scan_gap=(4.0, 4.0))
    session = session_on(world)
    ticks = dict(statuses(session))
    # The last scan before the gap is at 3.9 s; timeout max(1.0 s, 5 periods x 0.1 s) = 1.0 s: ERROR at the ticks
    # 5 .. 8 s (a tick sees the messages stamped before it, and the scans resume at 8.0 s), OK before and after.
    for t in (5.0, 6.0, 7.0, 8.0):
        assert ticks[t].level == "ERROR" and "scans stopped" in ticks[t].message, (t, ticks[t])
    assert ticks[6.0].values["input_rate_hz"] == "0.00"
    assert ticks[4.0].level == "OK" and ticks[9.0].level == "OK" and ticks[12.0].level == "OK"
    assert ticks[12.0].values["input_rate_hz"] != "0.00"
    # the strip marks it and the button seeks to its start
    levels = session.diagnostic_timeline()
    first, _, level = segments(levels)[0]
    assert level == "ERROR" and first - session.start == pytest.approx(5.0)
    assert list(jump_targets(levels, session.start).values())[0] == first
    cells = strip_cells(levels, session.start, session.duration)
    assert cells[5] == "ERROR" and cells[2] == "OK"
    # a seek back and a replay give the same levels (the ticks are on the log's clock)
    session.seek(session.start + 2.5)
    session.run_to_end()
    assert session.diagnostic_timeline() == levels


def test_no_pose_seed_after_the_startup_timeout_is_an_error(base):
    session = session_on(base, use_log_initial_pose=False)  # as a log without /initialpose
    session.run_to_end()
    end = session.end
    assert session.diagnostics(now=end).level == "OK"  # 8 s: still within the 30 s startup_timeout_s
    session.diagnostics_params = DiagnosticsParams(startup_timeout_s=5.0)
    late = session.diagnostics(now=end)
    assert late.level == "ERROR" and "no pose seed after 5 s" in late.message, late
    early = session.diagnostics(now=session.start + 4.0)
    assert "no pose seed" not in early.message


def test_missing_sensor_tf_is_a_warning(base, rewritten):
    ticks = statuses(session_on(base, rewritten["no_tf"]))
    # /initialpose at 0.5 s seeds the filter; every later scan fails base_footprint -> laser
    for t, status in ticks[2:]:
        assert status.level == "WARN" and status.message.startswith("TF lookup failing ("), (t, status)
    assert "scans skipped" in ticks[-1][1].message


def test_zero_stamped_scans_dropped_are_a_warning_with_their_count(base, rewritten):
    ticks = statuses(session_on(base, rewritten["zero"]))
    last = ticks[-1][1]
    assert last.level == "WARN" and f"{len(ZERO_STAMPED)} zero-stamped scans dropped" in last.message, last
    assert ticks[1][1].level == "OK"  # scans 20..22 are at 2.0-2.2 s (read ahead by the reorder window)


def test_effective_particles_below_the_fraction_is_a_warning(base):
    session = session_on(base)
    session.run_to_end()
    assert session.diagnostics().level == "OK"
    # n_eff <= particles always: a fraction of 1 must flag it; of 0 never.
    session.diagnostics_params = DiagnosticsParams(min_neff_fraction=1.0)
    status = session.diagnostics()
    assert status.level == "WARN" and "n_eff" in status.message and "below 1 x" in status.message, status
    session.diagnostics_params = DiagnosticsParams(min_neff_fraction=0.0)
    assert session.diagnostics().level == "OK"


def test_one_sharp_update_is_not_depletion_but_a_run_of_them_is():
    """The rule on the last updates' n_eff fractions: WARN only when min_neff_updates in a row are below."""
    state = EstimatorState(initialized=True, particles=np.zeros((2000, 3)), diagnostics={"n_eff": 5.0})

    def status(fractions, **params):
        view = SessionView(start=0.0, has_map=True, input_topic="/scan", input_stamps=np.array([9.9]),
                           last_update_stamp=9.9, recent_neff_fractions=np.array(fractions))  # fmt: skip
        return diagnose(view, state, now=10.0, params=DiagnosticsParams(**params))

    # the bundled sample at 27.8 s: 98 / 2000, then 5 / 2000 once, then 49 / 2000 (0.049, 0.0025, 0.025)
    assert status([0.049, 0.0025]).level == "OK"
    assert status([0.003, 0.004, 0.006]).level == "OK"  # the newest one recovered
    warned = status([0.049, 0.004, 0.003, 0.0025])
    assert warned.level == "WARN" and warned.message == "n_eff 5 below 0.005 x 2000 particles for 3 updates", warned
    assert status([0.049, 0.0025], min_neff_updates=1).level == "WARN"  # the old single-update rule, on request
    assert status([0.003, 0.0025], min_neff_updates=3).level == "OK"  # fewer updates than the run: not yet


def test_global_localization_on_a_standing_robot_is_pending(tmp_path_factory):
    world = make_sim_world(tmp_path_factory, duration=6.0, stand_still=4.0)
    params = dataclasses.replace(Laser2dParams(), global_localization_at_start=True)
    ticks = dict(statuses(session_on(world, use_log_initial_pose=False, params=params)))
    for t in (1.0, 2.0, 3.0):
        status = ticks[t]
        assert status.level == "WARN" and "relocalization pending" in status.message, (t, status)
        assert status.values["relocalization"].startswith("pending")
        assert int(status.values["relocalization_scans_used"]) >= 1
        assert "no pose seed" not in status.message  # a running search is a seed in progress


def test_a_log_with_only_odometry_has_no_map_and_no_scans(base, tmp_path):
    path = tmp_path / "odom_only.mcap"
    with open_log(base.log_path) as reader, Ros2McapWriter(path) as writer:
        for item in reader.messages(["/odom"]):
            writer.write(item.topic, item.msg, item.log_time)
    with pytest.raises(UserError, match="no sensor_msgs/msg/LaserScan"):
        Session(path)  # the product refuses it, naming what is missing ...
    with open_log(path) as reader:  # ... and what a node on this log would publish:
        view = SessionView(
            start=reader.index.start,
            has_map=reader.find_topic("nav_msgs/msg/OccupancyGrid") is not None,
            input_topic=reader.find_topic("sensor_msgs/msg/LaserScan"),
        )
    status = diagnose(view, EstimatorState(), now=view.start + 2.0)
    assert status.level == "ERROR" and status.message.startswith("no map; no scan topic"), status


def test_the_thresholds_are_declared_params_and_load_from_a_diagnostics_section(tmp_path):
    names = [info.name for info in spec(DiagnosticsParams)]
    assert names == [
        "startup_timeout_s", "input_timeout_s", "input_timeout_periods", "correction_timeout_s", "min_neff_fraction",
        "min_neff_updates",
    ]  # fmt: skip
    assert all(info.doc and info.low is not None and info.high is not None for info in spec(DiagnosticsParams))
    path = tmp_path / "p.yaml"
    path.write_text("backend: laser2d\ndiagnostics:\n  startup_timeout_s: 12\n  min_neff_fraction: 0.2\n")
    assert load_diagnostics_params(path) == DiagnosticsParams(startup_timeout_s=12.0, min_neff_fraction=0.2)
    path.write_text("diagnostics:\n  min_neff_fraction: 2.0\n")
    with pytest.raises(UserError, match="min_neff_fraction"):
        load_diagnostics_params(path)


def test_strip_bins_a_long_log_by_its_worst_level():
    levels = [(float(t), "WARN" if t == 130 else "OK") for t in range(0, 300)]
    cells = strip_cells(levels, 0.0, 299.0, cells=100)  # 3 s per cell
    assert len(cells) == 100 and cells[43] == "WARN" and cells[42] == "OK"
    assert strip_cells([], 0.0, 5.0) == [None] * 6
    assert np.all([c == "OK" for c in cells[:43]])

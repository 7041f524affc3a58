"""fusion3d's `status_state()` (the session's 1 Hz diagnostics ask for it instead of a whole `state()`, issue 22) is
`state()` field for field but the drawables and series, which the status does not read; so the session's
`diagnostics(now)` is the status of the full state, and an estimator without it is asked for its `state()`."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np

from prism_loc.backend import EstimatorState, status_state
from prism_loc.diagnostics import diagnose, status_name
from prism_loc.replay.open_session import open_session
from prism_loc.replay.session_diagnostics import note_skipped, session_view

SAMPLE3D = Path(__file__).resolve().parents[1] / "maps" / "sample3d"
UPDATES = 5


def _assert_same_but_drawn(cheap: EstimatorState, full: EstimatorState) -> None:
    assert cheap.drawables == {} and cheap.series == {}
    for f in fields(EstimatorState):
        if f.name not in ("drawables", "series"):
            np.testing.assert_equal(getattr(cheap, f.name), getattr(full, f.name), err_msg=f.name)


def test_fusion3d_status_state_is_its_state_without_drawables_and_the_diagnostics_match():
    session = open_session(
        backend="fusion3d",
        log_path=SAMPLE3D / "drive.mcap",
        map_path=SAMPLE3D / "map.pcd",
        params_path=SAMPLE3D / "fusion3d.yaml",
    )
    estimator = session.estimator
    _assert_same_but_drawn(estimator.status_state(), estimator.state())  # before the start: waiting
    compared = 0
    while compared < UPDATES and (result := session.step()) is not None:
        if result.update is None:
            continue
        full = estimator.state()
        assert "cloud" in full.drawables and "ellipsoids" in full.drawables and full.series  # what is left out
        _assert_same_but_drawn(estimator.status_state(), full)
        now = session.time
        view = session_view(
            session.start, session._backend, session.grid, session.topics, session._record, {}
        )  # no zero stamps in this log
        state = note_skipped(full, session.skipped_messages())
        expected = diagnose(view, state, now, session.diagnostics_params, status_name("fusion3d"))
        got = session.diagnostics(now)
        assert (got.name, got.level, got.message, got.values) == (
            expected.name,
            expected.level,
            expected.message,
            expected.values,
        )
        compared += 1
    assert compared == UPDATES


def test_an_estimator_without_status_state_is_asked_for_its_state():
    full = EstimatorState(message="from state()", drawables={"cloud": {}})
    assert status_state(type("StateOnly", (), {"state": lambda self: full})()) is full

"""A/B in the studio without a browser: a real viser server (port 0) and two real Sessions on a generated drive.

B runs beside A on the replay thread (`controller.companion`): every check reads both Sessions through that thread
(`controller.call`), and B's numbers are checked against a Session of B's parameters run alone, which is what
"in lockstep" has to mean: the same log, the same events and seed, B's own parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser
from polling import wait_until
from sim_fixtures import make_sim_world

from app.studio import params_io
from app.studio.studio import Source, Studio
from prism_loc import params as P
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.replay.session import Session

B_PARAMS = P.replace(Laser2dParams(), source="test", sigma_hit=0.05, max_particles=800)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return make_sim_world(tmp_path_factory, duration=20.0)


@pytest.fixture(scope="module")
def studio(world):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    studio = Studio(server, Source(log_path=str(world.log_path), map_path=str(world.map_yaml))).start()
    yield studio
    studio.close()
    server.stop()


@pytest.fixture
def loaded(studio):
    """A freshly opened session 1 s into the log, with B (B_PARAMS, uploaded as our YAML) loaded beside it."""
    studio.controller.playing = False
    studio.open(studio.source).result(30)
    studio.controller.call(lambda s: s.run_until(s.start + 1.0))
    studio.error = ""
    studio.ab.load_b_bytes("b.yaml", params_io.params_bytes(B_PARAMS, "laser2d")).result(30)
    assert studio.error == ""
    return studio


def both(studio):
    """(A, B) Sessions, read on the replay thread."""
    return studio.controller.call(lambda a: (a, studio.controller.companion and studio.controller.companion.session))


def alone(session: Session, params, t: float, seed: int = 0) -> Session:
    """A Session of `params` over the same log and events, run alone to t."""
    other = Session(session.log_path, grid=session.grid, params=params, seed=seed)
    for event in session.events:
        if event.kind == "initial_pose":
            other.post_initial_pose(*event.payload, event.stamp)
    other.run_until(t)
    return other


def assert_same_state(session: Session, expected: Session) -> None:
    got, want = session.estimator.state(), expected.estimator.state()
    np.testing.assert_array_equal(got.particles, want.particles)
    np.testing.assert_array_equal(got.pose, want.pose)
    assert len(session.updates) == len(expected.updates)


def redraw(studio) -> None:
    """Ask for a frame (a paused replay publishes one only on request; the plots refresh at most at 2 Hz)."""
    studio.controller.request_frame()


def layer(studio, key):
    return next(layer for layer in studio.layers if layer.key == key)


def panel(studio, title):
    return next(p for p in studio.panels if p.title == title)


def test_b_loaded_runs_with_its_own_parameters_at_as_time(loaded):
    a, b = both(loaded)
    assert b is not None and b is not a
    times = loaded.controller.call(lambda _a: (a.time, b.time))
    assert times[0] == times[1]
    assert b.params == B_PARAMS and a.params == Laser2dParams()
    assert b.log_path == a.log_path and b.seed == a.seed and b.topics == a.topics


def test_play_advances_both_sessions_together(loaded):
    loaded.controller.speed = math.inf
    loaded.controller.playing = True
    a, b = both(loaded)
    wait_until(lambda: loaded.controller.call(lambda _a: a.time) > a.start + 6.0, what="6 s of replay")
    loaded.controller.playing = False
    t_a, t_b = loaded.controller.call(lambda _a: (a.time, b.time))
    loaded.controller.speed = 1.0
    assert t_a == t_b
    # B in lockstep is B run alone over the same log to the same time, bit for bit; A differs (other parameters)
    expected = loaded.controller.call(lambda _a: alone(b, B_PARAMS, t_b))
    loaded.controller.call(lambda _a: assert_same_state(b, expected))
    assert len(b.updates) > 10
    pa, pb = loaded.controller.call(lambda _a: (a.estimator.state().particles, b.estimator.state().particles))
    assert len(pa) != len(pb) or not np.array_equal(pa, pb)


def test_a_seek_moves_both_to_the_same_time_and_state(loaded):
    a, b = both(loaded)
    for offset in (9.0, 4.0):
        loaded.controller.seek(a.start + offset)
        wait_until(lambda offset=offset: loaded.controller.call(lambda _a: a.time) == a.start + offset, what="seek")
        t_a, t_b = loaded.controller.call(lambda _a: (a.time, b.time))
        assert t_a == t_b == a.start + offset
    expected = loaded.controller.call(lambda _a: alone(b, B_PARAMS, a.start + 4.0))
    loaded.controller.call(lambda _a: assert_same_state(b, expected))


def test_a_rerun_from_start_restarts_both_with_the_seed(loaded):
    a, b = both(loaded)
    loaded.controller.call(lambda s: s.run_until(s.start + 5.0))
    loaded.rerun_from_start(seed=7).result(30)
    state = loaded.controller.call(lambda _a: (a.seed, b.seed, a.time, b.time, len(b.updates), b.params))
    assert state == (7, 7, a.start, a.start, 0, B_PARAMS)
    loaded.controller.call(lambda s: s.run_until(s.start + 3.0))
    expected = loaded.controller.call(lambda _a: alone(b, B_PARAMS, a.start + 3.0, seed=7))
    loaded.controller.call(lambda _a: assert_same_state(b, expected))


def test_an_initial_pose_posted_to_a_reaches_b_at_the_same_stamp(loaded):
    a, b = both(loaded)
    loaded.post_initial_pose(np.array([5.0, 4.0, 0.5]), np.diag([0.25, 0.25, 0.07])).result(10)
    seeds = loaded.controller.call(
        lambda _a: [[(e.stamp, e.payload[0].tolist()) for e in s.events if e.kind == "initial_pose"] for s in (a, b)]
    )
    assert seeds[0] == seeds[1] and seeds[0][-1][1] == [5.0, 4.0, 0.5]
    particles = loaded.controller.call(lambda _a: b.estimator.state().particles)
    np.testing.assert_allclose(particles[:, :2].mean(axis=0), [5.0, 4.0], atol=0.1)  # B re-seeded there too


def test_swap_exchanges_the_sessions_and_the_tuning_panel_shows_bs_parameters(loaded):
    a, b = both(loaded)
    loaded.ab.swap().result(10)
    new_a, new_b = both(loaded)
    assert new_a is b and new_b is a
    assert loaded.params == B_PARAMS
    assert panel(loaded, "Tuning").controls["sigma_hit"].value == 0.05
    loaded.ab.swap().result(10)
    assert both(loaded) == (a, b) and loaded.params == Laser2dParams()


def test_adopt_b_makes_bs_run_as_and_clears_b(loaded):
    a, b = both(loaded)
    loaded.ab.adopt_b().result(10)
    new_a, new_b = both(loaded)
    assert new_a is b and new_b is None
    assert loaded.params == B_PARAMS and panel(loaded, "Tuning").controls["max_particles"].value == 800
    loaded.set_param("sigma_hit", 0.1)  # tuning goes on from B's set
    assert loaded.params.sigma_hit == 0.1 and loaded.params.max_particles == 800


def test_b_as_a_copy_of_a_has_as_parameters_and_follows_as_tuning_only_when_reloaded(loaded):
    loaded.set_param("sigma_hit", 0.3)
    loaded.ab.copy_a_to_b().result(30)
    _, b = both(loaded)
    assert b.params.sigma_hit == 0.3
    loaded.set_param("sigma_hit", 0.25)  # A's tuning stays A's
    loaded.step_scan().result(10)
    assert loaded.controller.call(lambda _a: (b.params_in_effect.sigma_hit, b.estimator.params.sigma_hit)) == (0.3, 0.3)


def test_a_bad_b_upload_is_one_line_naming_the_file_and_loads_nothing(studio):
    studio.controller.playing = False
    studio.open(studio.source).result(30)
    studio.error = ""
    studio.ab.load_b_bytes("../../secret/bad.yaml", b"backend: laser2d\nparams:\n  sigma_hit: -1\n")
    assert studio.error.startswith("bad.yaml") and "sigma_hit" in studio.error and "\n" not in studio.error
    assert both(studio)[1] is None
    studio.error = ""
    studio.ab.swap()
    wait_until(lambda: studio.error, what="the error")
    assert "no B loaded" in studio.error


def test_ghost_layers_draw_b_and_hide_when_b_is_cleared(loaded):
    loaded.controller.call(lambda s: s.run_until(s.start + 6.0))
    ghosts = [layer(loaded, key) for key in ("ab/particles", "ab/estimate", "ab/trajectories")]
    wait_until(lambda: redraw(loaded) or all(g._handles for g in ghosts), what="B's ghost drawn")
    particles = layer(loaded, "ab/particles")
    assert particles.drawn == len(loaded.renderer.last_frame.b.state.particles)
    assert particles._handles["mesh"].name == "/ab/particles/mesh"
    assert np.all(particles._handles["mesh"].batched_colors[: particles.drawn] == (140, 210, 0))
    diagnostics, ab = panel(loaded, "Diagnostics"), panel(loaded, "A/B")
    plot = diagnostics.ab_error_plot
    wait_until(lambda: redraw(loaded) or (plot.visible and len(plot.data[0]) > 10), what="both errors on one plot")
    assert not diagnostics.error_plot.visible
    data = plot.data
    assert len(data) == 5 and np.isfinite(data[1]).sum() > 10 and np.isfinite(data[3]).sum() > 10
    wait_until(lambda: "| level |" in ab.table.content, what="the side-by-side table")
    assert f"sigma_hit {Laser2dParams().sigma_hit!r} -> 0.05" in ab.status.content and ab.swap.visible
    assert "| position error mean (m) |" in ab.table.content
    loaded.ab.clear_b().result(10)
    wait_until(lambda: redraw(loaded) or not any(g._handles for g in ghosts), what="B's ghost removed")
    wait_until(
        lambda: redraw(loaded) or (diagnostics.error_plot.visible and not diagnostics.ab_error_plot.visible),
        what="A's plot alone",
    )
    assert not ab.swap.visible and not ab.table.visible and ab.status.content.startswith("No B loaded")
    assert loaded.renderer.last_frame.b is None

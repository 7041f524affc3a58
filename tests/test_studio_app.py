"""The studio without a browser: a real viser server and a real Session on a simulated drive.

GUI edits are made the way viser delivers them (assigning a handle's value from another thread than the
renderer fires its callbacks), and the effect is read back through the replay thread (`controller.call`),
which runs actions in order, so a read posted after an edit sees the edit applied.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import viser
from polling import wait_until
from sim_fixtures import sim_world  # noqa: F401

from app.studio.studio import Source, Studio
from prism_loc.errors import UserError
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.messages import Odometry
from prism_loc.params import spec
from prism_loc.replay.session import Session


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=18400, verbose=False)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def studio(server, sim_world):  # noqa: F811
    studio = Studio(server, Source(log_path=str(sim_world.log_path), map_path=str(sim_world.map_yaml))).start()
    yield studio
    studio.close()


@pytest.fixture
def fresh(studio):
    """The studio with a freshly opened session (earlier tests' events gone), paused 1 s into the log.

    (Not at the start: an event posted at the first stamp comes after the first scan, by the Session's rule.)
    """
    studio.controller.playing = False
    studio.open(studio.source).result(30)
    studio.controller.call(lambda s: s.run_until(s.start + 1.0))
    studio.error = ""
    return studio


def panel(studio, title):
    return next(p for p in studio.panels if p.title == title)


def test_every_parameter_of_the_spec_has_a_control_of_its_kind(fresh):
    controls = panel(fresh, "Tuning").controls
    infos = spec(Laser2dParams)
    assert [i.name for i in infos] == list(controls)
    expected = {"float": viser.GuiSliderHandle, "int": viser.GuiSliderHandle, "bool": viser.GuiCheckboxHandle}
    expected |= {"choice": viser.GuiDropdownHandle, "str": viser.GuiTextHandle}
    for info in infos:
        handle = controls[info.name]
        allowed = (expected[info.kind], viser.GuiNumberHandle) if info.kind in ("int", "float") else expected[info.kind]
        assert isinstance(handle, allowed), info.name
        assert handle.value == info.default, info.name
        assert info.doc.rstrip(".")[:20] in handle.hint and (info.unit in handle.hint), info.name
        # a nav2 user sees the name they know, and nav2's default where ours departs from it
        assert info.nav2 is None or info.nav2 == info.name or f"nav2: {info.nav2}." in handle.hint, info.name
        assert (f"nav2's default: {info.nav2_default}." in handle.hint) == info.differs_from_nav2, info.name
        if info.kind == "choice":
            assert tuple(handle.options) == info.choices


def test_a_slider_change_reaches_the_estimator_from_the_next_update(fresh):
    slider = panel(fresh, "Tuning").controls["sigma_hit"]
    assert slider.value == Laser2dParams().sigma_hit
    slider.value = 0.35  # as a browser edit arrives: from a thread pool, not the renderer
    assert fresh.params.sigma_hit == 0.35
    events = fresh.controller.call(lambda s: [(e.kind, e.payload) for e in s.events])
    assert events[-1][0] == "params" and events[-1][1].sigma_hit == 0.35
    fresh.step_scan().result(10)  # the event applies when the replay passes its stamp, before the next update
    assert fresh.controller.call(lambda s: s.estimator.params.sigma_hit) == 0.35
    assert "sigma_hit" in fresh.tuning_status


def test_an_inconsistent_value_is_refused_with_its_name_and_the_control_reverts(fresh):
    controls = panel(fresh, "Tuning").controls
    controls["min_particles"].value = 5000  # above max_particles = 2000
    assert "min_particles" in fresh.error and "max_particles" in fresh.error
    assert controls["min_particles"].value == 500
    fresh.step_scan().result(10)
    assert fresh.controller.call(lambda s: s.estimator.params.min_particles) == 500


def test_download_reset_upload_round_trips_ours_and_nav2(fresh):
    controls = panel(fresh, "Tuning").controls
    controls["sigma_hit"].value = 0.3
    controls["max_beams"].value = 90
    changed = fresh.params
    ours, nav2 = fresh.params_yaml_bytes(nav2=False), fresh.params_yaml_bytes(nav2=True)
    assert b"amcl:" in nav2 and b"ros__parameters" in nav2 and b"backend: laser2d" in ours
    for name, content in (("ours.yaml", ours), ("nav2.yaml", nav2)):
        fresh.set_all_params(Laser2dParams())
        assert controls["sigma_hit"].value == Laser2dParams().sigma_hit and fresh.params == Laser2dParams()
        fresh.load_params_bytes(name, content)
        assert fresh.params == changed if name == "ours.yaml" else fresh.params.sigma_hit == 0.3
        assert controls["max_beams"].value == 90 and fresh.error == ""
    fresh.step_scan().result(10)
    assert fresh.controller.call(lambda s: s.estimator.params) == fresh.params


def test_an_upload_over_the_size_cap_is_refused_and_names_the_file(fresh):
    before = fresh.params
    fresh.load_params_bytes("../../etc/huge.yaml", b"#" * (2 << 20))
    assert fresh.error.startswith("huge.yaml: 2097152 bytes uploaded; a parameter file is at most 1048576 bytes")
    assert fresh.params == before


def test_the_replay_thread_advances_and_frames_get_drawn(fresh):
    drawn_before = fresh.renderer.drawn
    fresh.controller.speed = math.inf
    fresh.controller.playing = True
    start = fresh.controller.call(lambda s: s.start)
    wait_until(lambda: fresh.controller.call(lambda s: s.time) > start + 5.0, what="5 s of replay")
    fresh.controller.playing = False
    wait_until(lambda: fresh.renderer.drawn > drawn_before + 1, what="frames drawn")
    frame = wait_until(lambda: fresh.renderer.last_frame if fresh.renderer.last_frame.time > start + 5.0 else None)
    assert frame.state.particles is not None and len(frame.history["t"]) > 10
    particles = next(layer for layer in fresh.layers if layer.key == "particles")
    # the layer and last_frame are set one after the other by the render thread: wait for the pair to agree
    wait_until(
        lambda: particles.drawn == len(fresh.renderer.last_frame.state.particles), what="the frame's particles drawn"
    )
    fresh.controller.speed = 1.0


def test_step_one_scan_stops_right_after_the_next_scan(fresh, sim_world):  # noqa: F811
    fresh.controller.call(lambda s: s.seek(s.start + 3.0))
    result = fresh.step_scan().result(10)
    assert result.topic == "/scan"
    # the scan's stamp is one of the written scans, and the first after 3 s
    later = sim_world.scan_stamps[sim_world.scan_stamps > sim_world.start_stamp + 3.0]
    assert result.stamp == later[0]


def test_seek_back_then_forward_equals_an_uninterrupted_replay(fresh, sim_world):  # noqa: F811
    start = fresh.controller.call(lambda s: s.start)
    for offset in (12.0, 3.0, 12.0):
        fresh.controller.seek(start + offset)
        wait_until(lambda offset=offset: fresh.controller.call(lambda s: s.time) == start + offset, what="seek")
    seeked = fresh.controller.call(lambda s: s.estimator.state())
    straight = Session(sim_world.log_path, grid=fresh.controller.call(lambda s: s.grid))
    straight.run_until(start + 12.0)
    expected = straight.estimator.state()
    np.testing.assert_array_equal(seeked.particles, expected.particles)
    np.testing.assert_array_equal(seeked.weights, expected.weights)
    np.testing.assert_array_equal(seeked.pose, expected.pose)


def test_click_to_seed_reseeds_the_filter_where_the_rays_hit_the_ground(fresh):
    tool = panel(fresh, "Initial pose")
    tool._on_arm(None)
    # camera at (2, -6, 10): the first ray hits (5, 4, 0), the second (5, 7, 0): heading +y
    origin = np.array([2.0, -6.0, 10.0])
    assert tool.handle_ray(origin, np.array([3.0, 10.0, -10.0])) is None
    pose = tool.handle_ray(origin, np.array([3.0, 13.0, -10.0]))
    np.testing.assert_allclose(pose, [5.0, 4.0, math.pi / 2])
    state, events = fresh.controller.call(lambda s: (s.estimator.state(), list(s.events)))
    assert events[-1].kind == "initial_pose"
    np.testing.assert_allclose(events[-1].payload[0], pose)
    # RViz's InitialPoseTool covariance: 0.25 m^2, 0.25 m^2, (pi / 12)^2 = 0.06853892326654787 rad^2 (to the
    # 1e-7 viser keeps a slider's value at; rounded to the old 0.01 step it was 0.26^2 = 0.0676, 1.4 % off)
    np.testing.assert_allclose(np.diag(events[-1].payload[1]), [0.25, 0.25, 0.06853892326654787], rtol=1e-6)
    # 2000 particles drawn with sigma 0.5 m / 0.26 rad: the mean is off by sigma / sqrt(2000) (0.011 m,
    # 0.006 rad), so 5 standard errors give 0.06 m and 0.03 rad; the spread within 8 % (5 x 1 / sqrt(2 N))
    particles = state.particles
    assert len(particles) == 2000
    np.testing.assert_allclose(particles[:, :2].mean(axis=0), [5.0, 4.0], atol=0.06)
    assert abs(particles[:, 2].mean() - math.pi / 2) < 0.03
    np.testing.assert_allclose(particles[:, :2].std(axis=0), [0.5, 0.5], rtol=0.08)
    assert "seeded at (5.00, 4.00)" in tool.status.content
    assert tool.handle_ray(origin, np.array([3.0, 10.0, -10.0])) is None  # disarmed after two clicks


def test_a_click_that_misses_the_ground_says_so(fresh):
    tool = panel(fresh, "Initial pose")
    tool._on_arm(None)
    assert tool.handle_ray(np.array([0.0, 0.0, 10.0]), np.array([0.0, 1.0, 0.5])) is None
    assert "missed the ground" in tool.status.content
    tool._on_arm(None)  # cancel
    assert tool.status.content == "cancelled"


def test_a_topic_named_by_the_user_reaches_the_session(fresh):
    before = fresh.controller.session
    # /ground_truth is a PoseStamped: named as the scan topic, the Session refuses it, naming topic and types
    with pytest.raises(UserError, match=r"/ground_truth .*expected sensor_msgs/msg/LaserScan"):
        fresh.open(fresh.source.with_paths(topics={"scan": "/ground_truth"})).result(10)
    assert fresh.controller.session is before
    fresh.open(fresh.source.with_paths(topics={"scan": "/scan"})).result(30)
    assert fresh.controller.call(lambda s: s.topics["scan"]) == "/scan"
    fresh.open(fresh.source.with_paths(topics={})).result(30)


def test_bad_input_shows_in_the_page_and_the_session_keeps_running(fresh, tmp_path):
    before = fresh.controller.session
    future = fresh.open(fresh.source.with_paths(map_path=str(tmp_path / "nowhere.yaml")))
    with pytest.raises(UserError, match="nowhere.yaml"):
        future.result(10)
    assert "nowhere.yaml" in fresh.error and fresh.controller.session is before
    banner = panel(fresh, "Error")
    wait_until(lambda: "nowhere.yaml" in banner.text.content and banner.text.visible, what="the error banner")

    only_odometry = tmp_path / "odom_only.mcap"
    with Ros2McapWriter(only_odometry) as writer:
        for k in range(3):
            writer.write("/odom", Odometry(1.7e9 + k * 0.1, "odom", "base_link", np.zeros(3), np.array([0, 0, 0, 1.0]),
                                           np.zeros((6, 6)), np.zeros(3), np.zeros(3), np.zeros((6, 6))))  # fmt: skip
    with pytest.raises(UserError, match="LaserScan"):
        fresh.open(fresh.source.with_paths(log_path=str(only_odometry))).result(10)
    assert "LaserScan" in fresh.error and fresh.controller.session is before
    fresh.open(fresh.source).result(30)  # a corrected path opens again, and the banner goes
    assert fresh.controller.session is not before and fresh.error == ""
    wait_until(lambda: not banner.text.visible, what="the banner to hide")


def test_hiding_a_layer_hides_its_scene_nodes(fresh):
    particles = next(layer for layer in fresh.layers if layer.key == "particles")
    fresh.controller.call(lambda s: s.run_until(s.start + 2.0))
    wait_until(lambda: "mesh" in particles._handles, what="particles drawn")
    particles.visible = False
    assert particles._handles["mesh"].visible is False
    particles.visible = True
    assert particles._handles["mesh"].visible is True


def test_a_4000_by_4000_map_is_drawn_as_a_downsampled_texture_of_the_same_size(server):
    from app.studio.frame import Frame
    from app.studio.layers import MapLayer
    from prism_loc.maps.occupancy import OccupancyGrid

    data = np.zeros((4000, 4000), dtype=np.int8)
    data[::100, :] = 100  # one-cell walls every 5 m
    data[:, :50] = -1
    layer = MapLayer(server)
    layer.update(Frame(grid=OccupancyGrid(data, resolution=0.05, origin=np.array([-100.0, -100.0, 0.0]))))
    image = layer._handles["image"]
    # 4000 cells > 2048 px: factor 2, 2000 x 2000 px still covering 4000 x 0.05 = 200 m each way
    assert layer.texture_shape == (2000, 2000)
    assert (image.render_width, image.render_height) == (200.0, 200.0)
    np.testing.assert_allclose(image.position, [0.0, 0.0, -0.002])


def test_rerun_from_start_takes_the_seed_and_the_panel_parameters_as_the_base(fresh):
    controls = panel(fresh, "Tuning").controls
    controls["max_particles"].value = 1000
    fresh.rerun_from_start(7).result(10)
    seed, time_, start, events, base = fresh.controller.call(
        lambda s: (s.seed, s.time, s.start, list(s.events), s.params)
    )
    assert seed == 7 and time_ == start and base.max_particles == 1000
    assert [e.kind for e in events] == []  # the slider's parameter event became the base, not a later event
    assert "seed 7" in fresh.tuning_status


def test_rerun_from_here_replaces_later_parameter_changes(fresh):
    controls = panel(fresh, "Tuning").controls
    now = fresh.controller.call(lambda s: s.time)
    controls["z_hit"].value = 0.6
    fresh.rerun_from_here().result(10)
    events = fresh.controller.call(lambda s: [(e.stamp, e.kind, e.payload.z_hit) for e in s.events])
    assert events[-1] == (now, "params", 0.6)


def test_an_uploaded_nav2_file_sets_the_controls(fresh):
    nav2 = b"amcl:\n  ros__parameters:\n    use_sim_time: true\n    alpha1: 0.4\n    max_particles: 3000\n"
    fresh.load_params_bytes("robot_nav2.yaml", nav2)
    controls = panel(fresh, "Tuning").controls
    assert fresh.params.rot_noise_from_rot == 0.4 and controls["max_particles"].value == 3000
    fresh.load_params_bytes("typo.yaml", b"amcl:\n  ros__parameters:\n    alpha9: 1.0\n")
    assert "typo.yaml" in fresh.error and "alpha9" in fresh.error and fresh.params.rot_noise_from_rot == 0.4


def test_loop_starts_the_log_again_at_its_end(fresh):
    end = fresh.controller.call(lambda s: s.end)
    fresh.controller.call(lambda s: s.seek(end - 0.5))
    fresh.controller.loop = True
    fresh.controller.speed = math.inf
    fresh.controller.playing = True
    wait_until(lambda: fresh.controller.call(lambda s: s.time) < end - 1.0, what="the replay to wrap around")
    fresh.controller.playing = False
    fresh.controller.loop = False
    fresh.controller.speed = 1.0


def test_the_rate_is_never_negative_across_a_loop_wrap(fresh):
    end = fresh.controller.call(lambda s: s.end)
    fresh.controller.call(lambda s: s.seek(end - 1.5))
    fresh.controller.loop, fresh.controller.speed = True, 2.0
    rates = []
    fresh.controller.playing = True
    # the wrap comes ~0.75 s in at 2x on a quiet machine, later on a loaded one: sample the rate until it has come
    # and for 1 s after (at most 120 s)
    deadline, wrapped_at = time.monotonic() + 120.0, None
    while time.monotonic() < deadline and (wrapped_at is None or time.monotonic() < wrapped_at + 1.0):
        rates.append(fresh.controller.rate)
        if wrapped_at is None and fresh.controller.call(lambda s: s.time) < end - 1.5:
            wrapped_at = time.monotonic()
        time.sleep(0.05)
    wrapped = wrapped_at is not None
    fresh.controller.playing, fresh.controller.loop, fresh.controller.speed = False, False, 1.0
    assert wrapped and min(rates) >= 0.0 and max(rates) > 0.5


def test_pause_shows_play_and_paused_at_once(fresh):
    replay = panel(fresh, "Replay")
    fresh.controller.speed = 1.0
    replay._on_play(None)
    wait_until(lambda: fresh.renderer.last_frame.playing and replay.play.label == "Pause", what="the Pause button")
    wait_until(lambda: fresh.controller.rate > 0, what="a rate while playing")
    drawn = fresh.renderer.drawn
    replay._on_play(None)  # pause: no other event follows, yet the page must say so
    # Wait for the paused frame itself: on a loaded machine a frame submitted just before the pause (rate 1.0) can
    # be drawn after it, so "a new frame" alone is not the paused one. Without a frame for the pause this times out.
    wait_until(
        lambda: fresh.renderer.drawn > drawn and not fresh.renderer.last_frame.playing and replay.play.label == "Play",
        what="the paused frame and the Play button",
    )
    assert "paused" in replay.clock.content and fresh.renderer.last_frame.rate == 0.0


def test_play_at_the_end_of_the_log_plays_it_again(fresh):
    replay = panel(fresh, "Replay")
    end = fresh.controller.call(lambda s: s.run_to_end() and s.end)
    wait_until(lambda: getattr(fresh.renderer.last_frame, "done", False), what="a frame at the end")
    replay._on_play(None)
    assert fresh.controller.playing
    wait_until(lambda: fresh.controller.call(lambda s: s.time) < end - 1.0, what="the replay to start over")
    fresh.controller.playing = False


def test_a_slow_renderer_skips_frames_never_filter_updates(fresh, sim_world):  # noqa: F811
    """Drawing takes 0.2 s here (a slow link): the replay still runs every update, the renderer drops frames."""
    renderer = fresh.renderer
    draw, skipped_before, submitted_before = renderer._draw, renderer.skipped, renderer.submitted

    def slow_draw(frame):
        time.sleep(0.2)
        draw(frame)

    renderer._draw = slow_draw
    try:
        fresh.controller.call(lambda s: s.seek(s.start + 2.0))
        fresh.controller.speed = math.inf
        fresh.controller.playing = True
        wait_until(lambda: not fresh.controller.playing, what="the end of the log")
    finally:
        renderer._draw = draw
        fresh.controller.speed = 1.0
    updates = fresh.controller.call(lambda s: s.update_arrays().stamp.copy())
    straight = Session(sim_world.log_path, grid=fresh.controller.call(lambda s: s.grid))
    straight.run_to_end()
    np.testing.assert_array_equal(updates, straight.update_arrays().stamp)
    assert renderer.submitted - submitted_before >= 3, "the replay published frames while it ran"
    assert renderer.skipped > skipped_before


def test_global_localization_button_draws_the_candidates_it_finds(fresh):
    fresh.start_global_localization().result(10)
    events = fresh.controller.call(lambda s: [e.kind for e in s.events])
    assert events[-1] == "global_localization"
    for _ in range(40):  # the search runs on the next scans
        fresh.step_scan().result(10)
        state = fresh.controller.call(lambda s: s.estimator.state())
        if state.candidates is not None and len(state.candidates):
            break
    assert state.candidates is not None and len(state.candidates) > 0, state.relocalization
    layer = next(layer for layer in fresh.layers if layer.key == "candidates")

    def labelled() -> bool:  # the arrows first, then one label per arrow, drawn by the render thread
        handles = dict(layer._handles)
        labels = [name for name in handles if name.startswith("label_")]
        return "arrows" in handles and len(labels) == len(handles["arrows"].batched_positions) >= 1

    wait_until(labelled, what="a label on every candidate arrow")
    # Issue 5: each candidate is labelled with its score and its posterior (the state's own numbers).
    first = layer._handles["label_0"].text
    assert first == f"1: score {state.candidate_scores[0]:.2f} p {state.candidate_posteriors[0]:.2f}", first
    # ... and the state and the search time are on screen, in the panel and in the diagnostics table.
    search = f"{state.diagnostics['reloc_search_s']:.3f}"
    status = panel(fresh, "Global localization").status
    wait_until(lambda: state.relocalization in status.content and search in status.content, what="the status line")
    values = panel(fresh, "Diagnostics").values
    wait_until(lambda: f"| search time (s) | {search} |" in values.content, what="the search time row")
    assert f"| relocalization | {state.relocalization} |" in values.content


def test_candidate_labels_carry_the_score_then_the_posterior_once_there_is_one():
    from app.studio.seed_layers import candidate_label

    assert candidate_label(0, 0.934, None) == "1: score 0.93"
    assert candidate_label(2, 0.5, 0.046) == "3: score 0.50 p 0.05"


def test_without_an_initial_pose_the_page_says_to_set_one(fresh):
    def open_ignoring_the_logs_initial_pose(session):
        fresh.controller.session = Session(session.log_path, grid=session.grid, use_log_initial_pose=False)
        fresh.controller.session.run_until(fresh.controller.session.start + 2.0)

    tool = panel(fresh, "Initial pose")
    # The sample drive has /initialpose at +0.5 s: past it the hint is hidden (before it, rightly, shown).
    fresh.controller.call(lambda s: s.run_until(s.start + 1.0))
    fresh.controller.request_frame()
    wait_until(lambda: not tool.waiting.visible, what="the hint hidden once the log's /initialpose is in")
    try:
        fresh.controller.call(open_ignoring_the_logs_initial_pose)
        wait_until(lambda: tool.waiting.visible, what="the hint to set an initial pose")
        assert "waiting for an initial pose" in tool.waiting.content
    finally:
        fresh.open(fresh.source).result(30)


def test_shift_drag_on_the_map_seeds_from_the_press_towards_the_release(fresh):
    from types import SimpleNamespace

    tool = panel(fresh, "Initial pose")
    camera = SimpleNamespace(camera=SimpleNamespace(position=(0.0, 0.0, 10.0)))
    tool._on_drag(SimpleNamespace(phase="start", start_position=(3.0, 2.0, 0.0), client=camera))
    tool._on_drag(SimpleNamespace(phase="update", end_position=(2.0, 1.5, 5.0), client=camera))
    tool._on_drag(SimpleNamespace(phase="end", end_position=(3.0, 2.0, 5.0), client=camera))
    # the ray from (0, 0, 10) through (3, 2, 5) meets the ground at (6, 4): heading atan2(2, 3)
    event = fresh.controller.call(lambda s: s.events[-1])
    assert event.kind == "initial_pose"
    np.testing.assert_allclose(event.payload[0], [3.0, 2.0, math.atan2(2.0, 3.0)])


def test_the_reference_is_chosen_in_the_page_and_odometry_is_labelled_a_stand_in(fresh):
    choices = fresh.reference_choices
    assert choices["/ground_truth"] == "/ground_truth" and fresh.reference_in_use == "/ground_truth"
    assert choices["/odom (odometry: a stand-in, it drifts)"] == "/odom"
    source = panel(fresh, "Data")
    wait_until(lambda: source.reference.value == "/ground_truth", what="the Reference dropdown")
    fresh.set_reference("/odom").result(30)
    assert fresh.controller.call(lambda s: s.topics["reference"]) == "/odom"
    wait_until(lambda: source.reference.value.startswith("/odom"), what="the dropdown to follow")
    fresh.set_reference("/ground_truth").result(30)
    assert fresh.controller.call(lambda s: s.topics["reference"]) == "/ground_truth"


def test_a_camera_move_resizes_the_particles_and_the_robot_while_paused(fresh):
    """What viser's camera callback hands the View panel (position, look-at, fov), with the replay paused: the next
    frame is drawn at once, the particles 2.5 % and the robot 4 % of the view's height (app/studio/marker_size.py)."""
    from types import SimpleNamespace

    view = panel(fresh, "View")
    layers = {layer.key: layer for layer in fresh.layers}
    for height, expected in ((78.0, 2.0 ** (19 / 4)), (7.8, 2.0 ** (6 / 4))):  # 27.5 m and 2.75 m, rounded
        view._camera_moved(SimpleNamespace(position=(0.0, -0.02 * height, height), look_at=(0.0, 0.0, 0.0),
                                           fov=math.radians(20.0)))  # fmt: skip
        frame = wait_until(
            lambda expected=expected: (
                fresh.renderer.last_frame
                if fresh.renderer.last_frame.view_height_m == pytest.approx(expected)
                else None
            ),
            what=f"a frame drawn for a {expected:.2f} m view",
        )
        particles = layers["particles"]
        scales = np.asarray(particles._handles["mesh"].batched_scales)[: particles.drawn]
        assert particles.drawn == len(frame.state.particles) and np.allclose(scales, 0.025 * expected)
        assert layers["estimate"]._handles["frame"].axes_length == pytest.approx(0.04 * expected)
    fresh.set_view_height(None)

"""The studio in a real browser, on the bundled sample: the page renders the map and particles, play
advances time in every open page, a slider edit reaches the estimator, click-to-seed re-seeds the filter
where the user clicked, and seeking back then forward gives the same estimate as an uninterrupted replay.

Everything the browser does is checked through the server's state (the Session on the replay thread),
and the screenshots are checked with pixel statistics; they are kept in pytest's tmp_path for a human.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from browser_helpers import (
    PAGE_TIMEOUT_S,
    REPLAY_TIMEOUT_S,
    canvas_pixels,
    layers_offered_in_the_page,
    new_page,
    on_replay,
    settled_pixels,
    wait_for_the_studio,
    wait_until,
)
from PIL import Image

from app.studio import drawing
from app.studio.replay_panel import format_clock
from prism_loc.replay.session import Session

pytestmark = pytest.mark.browser

CANVAS_CENTER = (640, 400)  # the 3D canvas fills the 1280 x 800 viewport; the panel sits on the right


def control(page, handle):
    """The element of a GUI handle: viser gives it the handle's uuid as its id."""
    return page.locator(f'[id="{handle._impl.uuid}"]')


def number_input(page, handle):
    """The number box beside a slider."""
    return page.locator(f'xpath=//*[@id="{handle._impl.uuid}"]/following-sibling::*//input')


def panel(studio, title):
    return next(p for p in studio.panels if p.title == title)


def look_at(client, xy, height: float, south: float) -> None:
    """Camera `south` m south of and `height` m above xy, looking at it: screen right is world +x.

    Position first: viser's position setter moves look_at along by the same offset.
    """
    client.camera.fov = math.radians(75.0)  # the geometry below assumes it; the View panel's top-down uses 20
    client.camera.position = (float(xy[0]), float(xy[1]) - south, height)
    client.camera.look_at = (float(xy[0]), float(xy[1]), 0.0)


def click_until(page, xy, done, what: str, attempts: int = 10) -> None:
    """Click at `xy` until `done()` (the server saw it): the first click may come before the page armed."""
    for _ in range(attempts):
        page.mouse.click(*xy)
        try:
            wait_until(done, timeout=3.0, what=what)
            return
        except AssertionError:
            continue
    raise AssertionError(f"{what}: not seen by the server after {attempts} clicks")


def near(image: np.ndarray, rgb, tolerance: int = 12) -> float:
    """Fraction of pixels within `tolerance` of a colour in every channel."""
    return float(np.mean(np.all(np.abs(image.astype(int) - np.asarray(rgb)) <= tolerance, axis=-1)))


@pytest.mark.slow  # three pages, each settled and screenshot: CI's second stage
def test_before_a_pose_the_raw_scan_the_layers_and_the_legend_are_laser2d_s(viewer, served, tmp_path):
    """Paused at 0.3 s, before the log's /initialpose (0.5 s): the scan is drawn grey at the odometry pose, the Layers
    folder offers the planar layers and no 3D or B one, and the legend (open, first) explains what is on screen."""
    from app.studio.robot_layers import RAW_SCAN_RGB

    _, studio, _, _ = served
    page, client = viewer.page, viewer.client
    state = on_replay(studio, lambda s: (s.seek(s.start + 0.3), s.estimator.state())[1])
    assert not state.initialized and "raw_scan" in state.drawables, state.message
    raw = state.drawables["raw_scan"]["points"]
    look_at(client, raw.mean(axis=0), height=8.0, south=2.0)
    studio.controller.request_frame()
    with_scan = settled_pixels(page, tmp_path / "raw_scan.png")
    scan = next(layer for layer in studio.layers if layer.key == "scan")
    studio._toggle(scan, False)
    without = settled_pixels(page, tmp_path / "raw_scan_hidden.png", unlike=with_scan)
    studio._toggle(scan, True)
    grey = near(with_scan, RAW_SCAN_RGB, 30) - near(without, RAW_SCAN_RGB, 30)
    # hundreds of 6 cm points seen from 8 m (~4 px each): grey pixels that go with the scan layer (measured 0.2 %)
    assert grey * with_scan.shape[0] * with_scan.shape[1] > 300, f"{grey:.4f} of the view is the raw scan ({tmp_path})"

    offered = layers_offered_in_the_page(page, studio)
    assert {"map", "particles", "scan", "candidates", "trajectories"} <= offered, offered
    assert not offered & {"map_cloud", "ellipsoids", "scored_cloud", "markers", "ab/particles"}, offered
    legend = page.get_by_text("click where it fits").first  # the legend folder: open, first, no click needed
    legend.wait_for(state="visible", timeout=1e3 * PAGE_TIMEOUT_S)
    text = legend.inner_text()
    assert "occupied" in text and "map cloud" not in text and "NDT voxels" not in text, text
    page.screenshot(path=str(tmp_path / "laser2d_before_a_pose.png"))


def test_the_page_renders_the_map_and_the_particles(viewer, served, tmp_path):
    _, studio, _, _ = served
    page, client = viewer.page, viewer.client
    grid = on_replay(studio, lambda s: s.seek(s.start + 3.0) or s.grid)
    width, height = grid.extent
    centre = grid.origin[:2] + [width / 2, height / 2]
    look_at(client, centre, height=1.1 * max(width, height), south=0.2 * height)
    whole = settled_pixels(page, tmp_path / "map.png")
    # Not blank, and the map's three states are all on screen (colours of app/studio/drawing.py)
    assert whole.std() > 20
    assert near(whole, drawing.FREE_RGB) > 0.05, "free space"
    assert near(whole, (20, 20, 28), 30) > 0.003, "walls"
    assert near(whole, (176, 186, 204)) > 0.01, "unknown space"

    pose = on_replay(studio, lambda s: s.estimator.state().pose)
    # a freshly seeded cloud (RViz's sigmas): a tracking filter's particles sit under the robot, a seed spreads them
    studio.post_initial_pose(pose, np.diag([0.25, 0.25, 0.0685])).result(REPLAY_TIMEOUT_S)
    look_at(client, pose[:2], height=4.0, south=1.0)
    with_particles = settled_pixels(page, tmp_path / "particles.png", unlike=whole)
    particles = next(layer for layer in studio.layers if layer.key == "particles")
    assert particles.drawn >= 500
    particles.visible = False
    studio.controller.request_frame()
    without = settled_pixels(page, tmp_path / "no_particles.png", unlike=with_particles)
    particles.visible = True
    changed = np.any(np.abs(with_particles.astype(int) - without.astype(int)) > 30, axis=-1)
    # hundreds of arrows ~0.2 m long seen from 4 m: thousands of pixels change when they are hidden
    assert changed.sum() > 2000, f"only {changed.sum()} pixels show particles ({tmp_path})"
    studio.open(studio.source).result(REPLAY_TIMEOUT_S)  # the seed posted here is not the later tests' business


def clock_text(page) -> str:
    return page.get_by_text(re.compile(r"\d:\d\d\.\d / \d:\d\d\.\d")).first.inner_text()


def test_the_default_view_is_top_down_on_the_whole_map(viewer, served, tmp_path):
    _, studio, _, _ = served
    page = viewer.page
    # first somewhere else (a close view of the map's corner), so the fit is a change the page must draw
    grid = on_replay(studio, lambda s: s.grid)
    look_at(viewer.client, grid.origin[:2] + 1.0, height=3.0, south=1.0)
    elsewhere = settled_pixels(page, tmp_path / "before_fit.png")
    view = panel(studio, "View")
    view.mode.value = "top-down"
    view.fit_map()  # what a new page gets on open: the View panel's top-down fit
    shot = settled_pixels(page, tmp_path / "top_down.png", unlike=elsewhere)
    free = np.all(np.abs(shot.astype(int) - drawing.FREE_RGB.astype(int)) <= 6, axis=-1)
    assert free.mean() > 0.25, f"{free.mean():.2f} of the view is free space ({tmp_path})"
    # the map's centre is in the middle of the view the panel leaves free, not under the panel
    cols = np.flatnonzero(free.sum(axis=0) > 0.2 * free.shape[0])
    assert abs((cols[0] + cols[-1]) / 2 - free.shape[1] / 2) < 0.1 * free.shape[1], (cols[0], cols[-1])


@pytest.mark.slow  # two browsers over seconds of replay: CI's second stage
def test_play_advances_time_and_every_browser_sees_the_same(viewer, chromium, served, tmp_path):
    _, studio, url, _ = served
    page = viewer.page
    on_replay(studio, lambda s: s.seek(s.start))
    second = new_page(chromium.new_context(viewport={"width": 1280, "height": 800}))  # another browser
    second.goto(url)
    wait_for_the_studio(second, studio)
    # dispatched, not clicked: a click waits for the button to be "stable", which a panel re-rendered at 15 Hz under
    # a loaded machine's software WebGL did not give it within 120 s; the event is the same one React handles
    page.get_by_role("button", name="Play").dispatch_event("click")
    wait_until(
        lambda: on_replay(studio, lambda s: s.time - s.start) > 1.0, timeout=REPLAY_TIMEOUT_S, what="1 s of replay"
    )
    page.get_by_role("button", name="Pause").dispatch_event("click")
    wait_until(lambda: not studio.controller.playing, timeout=PAGE_TIMEOUT_S, what="the pause to reach the server")
    elapsed = on_replay(studio, lambda s: s.time - s.start)
    assert elapsed > 0.5 and not studio.controller.playing
    # the paused clock, m:ss.s, in both pages (software WebGL on 2 cores can take a few seconds to catch up)
    duration = on_replay(studio, lambda s: s.duration)
    expected = f"t {format_clock(elapsed)} / {format_clock(duration)}"
    texts: list[str] = []

    def both_paused() -> bool:
        texts[:] = [clock_text(p) for p in (page, second)]
        return all(t.startswith(expected) and "paused" in t for t in texts)

    wait_until(both_paused, timeout=PAGE_TIMEOUT_S, what=f"{expected!r}, paused, in both pages")
    second.context.close()
    # The live plot draws its series: pixels of the ESS stroke (#00aa50) inside the plot's box. viser 1.1.1's
    # uPlot mounted on empty data never drew later data (blank plots until the panel hid plots without data).
    ess_stroke = np.array([0x00, 0xAA, 0x50])
    title = page.get_by_text("ESS and particle count", exact=True)
    plot = page.locator("div", has=title).filter(has=page.locator("canvas")).last
    wait_until(plot.is_visible, timeout=PAGE_TIMEOUT_S, what="the ESS plot in the page")
    shot = tmp_path / "ess_plot.png"
    plot.screenshot(path=str(shot))
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    stroke = np.count_nonzero(np.abs(pixels - ess_stroke).max(axis=-1) < 40)
    assert stroke > 50, f"{stroke} pixels of the ESS line in {shot}"


def test_a_slider_edit_in_the_page_reaches_the_estimator(viewer, served):
    _, studio, _, _ = served
    page = viewer.page
    on_replay(studio, lambda s: s.seek(s.start + 1.0))
    page.get_by_text("Tuning", exact=True).click()
    page.get_by_text("Sensor", exact=True).click()
    box = number_input(page, panel(studio, "Tuning").controls["sigma_hit"])
    box.fill("0.35")
    box.press("Enter")
    wait_until(lambda: studio.params.sigma_hit == 0.35, timeout=PAGE_TIMEOUT_S, what="sigma_hit from the page")
    studio.step_scan().result(REPLAY_TIMEOUT_S)
    assert on_replay(studio, lambda s: s.estimator.params.sigma_hit) == 0.35
    studio.set_all_params(type(studio.params)())


def test_click_to_seed_reseeds_the_filter_where_the_user_clicked(viewer, served, tmp_path):
    _, studio, _, _ = served
    page, client = viewer.page, viewer.client
    # a free place: where the robot was (the reference, or else the estimate) 2 s in
    path = on_replay(studio, lambda s: s.seek(s.start + 2.0) or s.reference_path())
    target = path[-1, 1:3] if len(path) else on_replay(studio, lambda s: s.estimator.state().pose[:2])
    before = canvas_pixels(page, tmp_path / "before_seed_view.png")
    look_at(client, target, height=12.0, south=4.0)
    settled_pixels(page, tmp_path / "seed_view.png", unlike=before)
    seeds = panel(studio, "Initial pose")
    page.get_by_role("button", name="Set initial pose").click()
    wait_until(lambda: seeds._armed, timeout=PAGE_TIMEOUT_S, what="the tool to arm")
    # the page learns of the click handler over the websocket: click until the server has the position
    click_until(page, CANVAS_CENTER, lambda: seeds._tool.first is not None, what="the position click")
    page.mouse.click(CANVAS_CENTER[0] + 150, CANVAS_CENTER[1])  # same screen row, to the right: heading +x
    events = wait_until(
        lambda: [e for e in on_replay(studio, lambda s: list(s.events)) if e.kind == "initial_pose"],
        timeout=PAGE_TIMEOUT_S,
        what="the initial pose event",
    )
    pose = events[-1].payload[0]
    # the page's sigma sliders left as they came: RViz's covariance 0.25, 0.25, (pi / 12)^2 rad^2
    np.testing.assert_allclose(np.diag(events[-1].payload[1]), [0.25, 0.25, 0.06853892326654787], rtol=1e-6)
    # one pixel is ~2 * 12.6 m * tan(37.5 deg) / 800 px = 0.024 m here: within 0.1 m of the target
    np.testing.assert_allclose(pose[:2], target, atol=0.1)
    assert abs(pose[2]) < 0.02
    particles = on_replay(studio, lambda s: s.estimator.state().particles)
    np.testing.assert_allclose(particles[:, :2].mean(axis=0), pose[:2], atol=0.06)  # 5 x 0.5 / sqrt(2000)
    assert "seeded at" in panel(studio, "Initial pose").status.content


@pytest.mark.slow  # click-to-seed's drag variant: CI's second stage
def test_shift_drag_on_the_map_reseeds_from_the_press_towards_the_release(viewer, served, tmp_path):
    _, studio, _, _ = served
    page, client = viewer.page, viewer.client
    path = on_replay(studio, lambda s: s.seek(s.start + 4.0) or s.reference_path())
    target = path[-1, 1:3] if len(path) else on_replay(studio, lambda s: s.estimator.state().pose[:2])
    before = canvas_pixels(page, tmp_path / "before_drag_view.png")
    look_at(client, target, height=12.0, south=4.0)
    settled_pixels(page, tmp_path / "drag_view.png", unlike=before)
    count = len([e for e in on_replay(studio, lambda s: list(s.events)) if e.kind == "initial_pose"])
    page.keyboard.down("Shift")
    page.mouse.move(*CANVAS_CENTER)
    page.mouse.down()
    for step in range(1, 11):  # towards the top of the screen: world +y, heading pi/2
        page.mouse.move(CANVAS_CENTER[0], CANVAS_CENTER[1] - 15 * step)
        page.wait_for_timeout(50)
    page.mouse.up()
    page.keyboard.up("Shift")
    events = wait_until(
        lambda: [e for e in on_replay(studio, lambda s: list(s.events)) if e.kind == "initial_pose"][count:],
        timeout=PAGE_TIMEOUT_S,
        what="the dragged initial pose",
    )
    pose = events[-1].payload[0]
    np.testing.assert_allclose(pose[:2], target, atol=0.1)  # the press at the centre, as for a click
    assert abs(pose[2] - math.pi / 2) < 0.02


def test_seek_back_then_forward_in_the_page_equals_an_uninterrupted_replay(viewer, served):
    _, studio, _, source = served
    page = viewer.page
    studio.open(studio.source).result(REPLAY_TIMEOUT_S)  # no events from the tests before
    timeline = number_input(page, panel(studio, "Replay").timeline)
    start = on_replay(studio, lambda s: s.start)
    for offset in ("12", "3", "12"):
        timeline.fill(offset)
        timeline.press("Enter")
        wait_until(
            lambda o=offset: on_replay(studio, lambda s: s.time) == start + float(o),
            timeout=REPLAY_TIMEOUT_S,
            what=f"seek {offset}",
        )
    seeked = on_replay(studio, lambda s: s.estimator.state())
    straight = Session(source.log_path, grid=on_replay(studio, lambda s: s.grid))
    straight.run_until(start + 12.0)
    np.testing.assert_array_equal(seeked.particles, straight.estimator.state().particles)
    np.testing.assert_array_equal(seeked.pose, straight.estimator.state().pose)
    assert math.isfinite(seeked.pose[0])


def test_the_pages_own_open_button_opens_the_data_set(viewer, served, tmp_path):
    # Data -> Open always failed ("internal error in _on_open: TypeError ... NoneType", Path(None)) unless the
    # studio was started with --params, as this one is not; the tests called studio.open() and missed it (issue 20)
    _, studio, _, _ = served
    page = viewer.page
    before = studio.controller.session
    button = page.locator(f'[id="{panel(studio, "Data").open._impl.uuid}"]')
    if not button.is_visible():  # the folder is closed: open it by its title bar (the folder's top left)
        page.get_by_text("Data", exact=True).click(position={"x": 12, "y": 12}, timeout=120000)  # a loaded machine
    button.wait_for(state="visible")
    page.screenshot(path=str(tmp_path / "data.png"))
    button.click(timeout=120000)
    wait_until(lambda: studio.controller.session is not before or studio.error, what="the page's Open to finish")
    page.screenshot(path=str(tmp_path / "opened.png"))
    assert studio.error == "" and studio.controller.session is not before

"""The studio in a real browser on the 3D sample (`maps/sample3d`, backend ndt3d): the map cloud draws in its
height colours, the scored scan cloud draws its green / red score colours around the robot, and the NDT voxel
ellipsoids (off by default) change the view when turned on and leave it when turned off.

The checks are pixel statistics on screenshots (kept in pytest's tmp_path for a human), each taken once the view
has settled (`settled_pixels`), and what they count is tied to a layer by hiding it: colours that go with the layer
were drawn by it.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import (
    PAGE_TIMEOUT_S,
    REPLAY_TIMEOUT_S,
    free_port,
    layers_offered_in_the_page,
    new_page,
    on_replay,
    settled_pixels,
    wait_for_the_studio,
    wait_until,
)

from app.studio import drawing
from prism_loc.backend import full_pose

pytestmark = pytest.mark.browser

SAMPLE3D = Path(__file__).resolve().parents[2] / "maps" / "sample3d"
VIEWPORT = {"width": 1280, "height": 800}
CANVAS_CENTRE = (640, 400)  # the camera's look-at point on screen: the canvas fills the viewport
ADVANCE_S = 5.0  # s of replay: past the /initialpose (0.5 s) and the first updates (converged at 3.3 s)
FUSION_ADVANCE_S = 4.0
SEEK_TO_S = 8.0


def on_colormap(image: np.ndarray, stops: np.ndarray, tolerance: float = 25.0, min_chroma: float = 40) -> np.ndarray:
    """(K,) position t in [0, 1] along the colour map of every pixel within `tolerance` of it (NaN: farther).

    Points are a few pixels each and anti-aliased into the background; their cores keep the map's colour.
    """
    curve = drawing.colormap(np.linspace(0.0, 1.0, 64), stops).astype(float)  # (64, 3)
    pixels = image.reshape(-1, 3).astype(float)
    pixels = pixels[np.ptp(pixels, axis=1) > min_chroma]  # coloured: not the white background or grey text
    t = np.full(len(pixels), np.nan)
    for start in range(0, len(pixels), 10_000):  # (10000, 64) distances at a time
        chunk = pixels[start : start + 10_000]
        distance = np.linalg.norm(chunk[:, None, :] - curve[None, :, :], axis=-1)
        nearest = distance.argmin(axis=1)
        close = distance[np.arange(len(chunk)), nearest] <= tolerance
        t[start : start + 10_000][close] = nearest[close] / 63.0
    return t


def layer(studio, key: str):
    return next(candidate for candidate in studio.layers if candidate.key == key)


def show(studio, key: str, visible: bool) -> None:
    """What the Layers folder's checkbox does (`Studio._toggle`): the layer's visibility, then a fresh frame."""
    studio._toggle(layer(studio, key), visible)


def look_at(client, target, height: float, south: float) -> None:
    """Camera `south` m south of and `height` m above `target` (3,), looking at it (position first, as viser
    moves look_at along with a new position)."""
    x, y, z = (float(v) for v in target)
    client.camera.position = (x, y - south, z + height)
    client.camera.look_at = (x, y, z)


@pytest.fixture(scope="module")
def served3d():
    from app.studio.server import start_studio
    from app.studio.studio import Source

    if not (SAMPLE3D / "map.pcd").exists():
        pytest.skip(f"{SAMPLE3D} not found")
    server, studio = start_studio("127.0.0.1", free_port(), None)
    source = Source(log_path=str(SAMPLE3D / "drive.mcap"), map_path=str(SAMPLE3D / "map.pcd"), backend="ndt3d")
    studio.open(source).result(REPLAY_TIMEOUT_S)
    yield server, studio
    studio.close()
    server.stop()


@pytest.fixture(scope="module")
def page3d(chromium, served3d):
    """(page, client) of one page for the module: a page load costs seconds of software WebGL on 2 cores."""
    server, studio = served3d
    before = set(server.get_clients())
    page = new_page(chromium, viewport=VIEWPORT)
    page.goto(studio.url)  # the link with the token
    new = wait_until(lambda: set(server.get_clients()) - before, timeout=PAGE_TIMEOUT_S, what="the page to connect")
    wait_for_the_studio(page, studio)
    yield page, server.get_clients()[max(new)]
    page.close()


def test_before_a_pose_the_raw_cloud_is_drawn_grey_in_the_odom_frame(page3d, served3d, tmp_path):
    """At 0.3 s, before the log's /initialpose (0.5 s): ndt3d's last cloud as received, grey, in the odom frame
    (drawn with map = odom), and the legend says to click where it fits. First in the module: 3 clouds of replay."""
    from app.studio.robot_layers import RAW_SCAN_RGB

    page, client = page3d
    _, studio = served3d
    state = on_replay(studio, lambda s: (s.seek(s.start + 0.3), s.estimator.state())[1])
    assert not state.initialized and state.drawables["raw_cloud"]["frame"] == "odom", state.message
    raw = state.drawables["raw_cloud"]["points"]
    assert len(raw) > 2800  # the sample's 2,819-3,226 returns a sweep, all of them
    look_at(client, raw.mean(axis=0), height=20.0, south=8.0)
    studio.controller.request_frame()
    page.get_by_text("click where it fits").first.wait_for(state="visible", timeout=1e3 * PAGE_TIMEOUT_S)
    with_raw = settled_pixels(page, tmp_path / "raw_cloud.png")
    show(studio, "raw_cloud", False)
    without = settled_pixels(page, tmp_path / "raw_cloud_hidden.png", unlike=with_raw)
    show(studio, "raw_cloud", True)
    grey = color_pixels(with_raw, RAW_SCAN_RGB, tolerance=30) - color_pixels(without, RAW_SCAN_RGB, tolerance=30)
    # ~3,200 points of 0.15 m from ~22 m, ~10 px each: measured 32,000 grey pixels with the layer, none without it
    assert grey > 5000, f"{grey} grey pixels of the raw cloud ({tmp_path})"


def test_map_cloud_scan_cloud_and_voxels_draw(page3d, served3d, tmp_path):
    page, client = page3d
    _, studio = served3d
    on_replay(studio, lambda s: s.run_until(s.start + ADVANCE_S))
    state = on_replay(studio, lambda s: s.estimator.state())
    assert state.initialized and state.level == "OK", state.message
    assert len(state.drawables["cloud"]["points"]) > 100 and len(state.drawables["ellipsoids"]["means"]) > 100
    robot = full_pose(state.pose, state.covariance, state.position, state.orientation)[0]

    # 1. The whole map from the oblique view: by height in viridis halfway to white, lavender ground at z = 0 to pale
    # yellow roofs.
    look_at(client, (0.0, 0.0, 0.0), height=30.0, south=25.0)
    whole = settled_pixels(page, tmp_path / "map_cloud.png")
    t = on_colormap(whole, drawing.MAP_HEIGHT_STOPS, min_chroma=25)
    t = t[np.isfinite(t)]
    # 58,499 points of 0.05 m from ~40 m, anti-aliased: 1.5 % of the view is on the colour curve (measured), low
    # (the ground, the wall bases) to high (roofs at 4-7 m)
    assert len(t) > 0.005 * whole.shape[0] * whole.shape[1], f"{len(t)} height-coloured pixels ({tmp_path})"
    low, high = np.mean(t < 0.3), np.mean(t > 0.7)
    assert low > 0.2 and high > 0.03, f"heights low {low:.2f}, high {high:.2f} of the cloud's pixels ({tmp_path})"

    # 2. Close to the robot: the scored scan cloud around it, green where it fits the map, red / amber where not.
    look_at(client, robot, height=9.0, south=6.0)
    close = settled_pixels(page, tmp_path / "scan_cloud.png", unlike=whole)
    show(studio, "scored_cloud", False)
    no_scan = settled_pixels(page, tmp_path / "no_scan_cloud.png", unlike=close)
    show(studio, "scored_cloud", True)
    cx, cy = CANVAS_CENTRE
    window = (slice(cy - 300, cy + 300), slice(cx - 400, None))  # around the robot, up to the panel's edge

    def score_pixels(image: np.ndarray) -> tuple[int, int]:
        """(red, green) pixels on the score colour map: values < 0.25 and > 0.75 (amber between)."""
        t = on_colormap(image[window], drawing.SCORE_STOPS, tolerance=30.0)
        return int(np.sum(t < 0.25)), int(np.sum(t > 0.75))

    (red, green), (red0, green0) = score_pixels(close), score_pixels(no_scan)
    # 600 points of 0.08 m from ~11 m coloured by ndt3d's per-point term of Magnusson eq. 6.10 over its best. The
    # ground is left out of the score (score_ground_clearance), so the drawn points are walls and poles, most near a
    # voxel's mean: measured +190 red, +2400 green pixels (with the ground, +2000 red, +1600 green). Without the
    # layer what stays is the 6-DoF axes' red and green and a few map pixels.
    gained = (red - red0) + (green - green0)
    assert gained > 1000 and green - green0 > 500, f"red {red0} -> {red}, green {green0} -> {green} ({tmp_path})"

    # 3. The NDT voxels, off by default: on, they cover the view near the robot in plasma colours; off, gone.
    voxels = layer(studio, "ellipsoids")
    assert not voxels.visible
    before = settled_pixels(page, tmp_path / "voxels_off.png")
    show(studio, "ellipsoids", True)
    with_voxels = settled_pixels(page, tmp_path / "voxels_on.png", unlike=before)
    changed = np.any(np.abs(with_voxels.astype(int) - before.astype(int)) > 30, axis=-1)
    # up to 3000 ellipsoids of about 1 m in the nearest metres: a large part of the view changes
    assert changed.mean() > 0.10, f"voxels changed {changed.mean():.3f} of the view ({tmp_path})"
    show(studio, "ellipsoids", False)
    after = settled_pixels(page, tmp_path / "voxels_off_again.png", unlike=with_voxels)
    back = np.any(np.abs(after.astype(int) - before.astype(int)) > 30, axis=-1)
    # off again, the voxels' change is undone; what remains is depth-order jitter among the map's coincident point
    # sprites, spread evenly over the view (measured 0.07-0.2 per 100 px block), not the ellipsoids' blobs
    assert back.mean() < 0.25 * changed.mean(), (
        f"{back.mean():.3f} still differs, {changed.mean():.3f} did ({tmp_path})"
    )


def test_ndt3d_offers_its_layers_and_legend_and_says_when_it_is_seeking(page3d, served3d, tmp_path):
    """At 5 s, as after the test above: the Layers folder offers the cloud layers and no occupancy-map, GNSS or B one,
    the legend (open, first) explains the map cloud, and a seek forward says "seeking to t" until it is done."""
    import re

    page, _ = page3d
    _, studio = served3d
    on_replay(studio, lambda s: s.run_until(s.start + ADVANCE_S))  # nothing to do after the test above
    offered = layers_offered_in_the_page(page, studio)
    assert {"map_cloud", "ellipsoids", "scored_cloud", "particles", "pose3d"} <= offered, offered
    assert not offered & {"map", "grid", "likelihood", "markers", "candidates", "ab/particles"}, offered
    legend = page.get_by_text("map cloud by height, low to high").first
    legend.wait_for(state="visible", timeout=1e3 * PAGE_TIMEOUT_S)
    text = legend.inner_text()
    # the voxels are off by default: offered in Layers, not explained until shown
    assert "scan by score" in text and "occupied" not in text and "NDT voxels" not in text, text

    # The seek is held until the page has shown its state: how long a seek takes depends on the snapshots the
    # replay has and on the machine, and a quick one could come and go between two looks at the page.
    session = studio.controller.session
    release = threading.Event()
    replay_seek = session.seek

    def held_seek(t: float) -> None:
        release.wait(timeout=REPLAY_TIMEOUT_S)
        replay_seek(t)

    target = on_replay(studio, lambda s: s.start) + SEEK_TO_S
    session.seek = held_seek
    try:
        studio.controller.seek(target)
        seeking = page.get_by_text(re.compile(r"seeking to t 0:0" + f"{SEEK_TO_S:.1f}".replace(".", r"\."))).first
        seeking.wait_for(state="visible", timeout=1e3 * PAGE_TIMEOUT_S)
        page.screenshot(path=str(tmp_path / "seeking.png"))
    finally:
        release.set()
        del session.seek
    seeking.wait_for(state="hidden", timeout=1e3 * REPLAY_TIMEOUT_S)  # done: the clock reads the new time
    assert on_replay(studio, lambda s: s.time) == pytest.approx(target, abs=0.2)
    page.get_by_text(re.compile(r"0:0" + f"{SEEK_TO_S:.1f}".replace(".", r"\.") + r" / ")).first.wait_for(
        state="visible", timeout=1e3 * PAGE_TIMEOUT_S
    )


def color_pixels(image: np.ndarray, rgb, tolerance: int = 40) -> int:
    return int(np.count_nonzero(np.abs(image.astype(int) - np.array(rgb)).max(axis=-1) < tolerance))


def hex_rgb(color: str) -> tuple[int, int, int]:
    return tuple(int(color[k : k + 2], 16) for k in (1, 3, 5))


def test_fusion3d_plots_over_time_and_the_gnss_track(page3d, served3d, tmp_path):
    """fusion3d on the sample: the innovation, bias and since-correction plots mount and draw their series, the ESS
    plot stays hidden, and the GNSS fixes' track is drawn with the trajectories (teal, gone when they are hidden)."""
    from PIL import Image

    from app.studio.robot_layers import TrajectoryLayer
    from app.studio.series_plots import AXIS_HEX, SOURCES
    from app.studio.studio import Source

    page, client = page3d
    _, studio = served3d
    source = Source(log_path=str(SAMPLE3D / "drive.mcap"), map_path=str(SAMPLE3D / "map.pcd"), backend="fusion3d",
                    params_path=str(SAMPLE3D / "fusion3d.yaml"))  # fmt: skip
    studio.open(source).result(REPLAY_TIMEOUT_S)
    # 4 s of log, no more: the track, the markers and every plot's series are there by then (the sample's fixes come
    # at 5 Hz: 16 by 4 s, measured), and a loaded machine replays fusion3d at ~7 s per log second
    on_replay(studio, lambda s: s.run_until(s.start + FUSION_ADVANCE_S))
    state = on_replay(studio, lambda s: s.estimator.state())
    assert state.initialized and len(state.drawables["track"]["points"]) >= 12, state.message
    trajectories = layer(studio, "trajectories")
    diagnostics = next(p for p in studio.panels if p.title == "Diagnostics")
    plots = diagnostics.series_plots
    wait_until(
        lambda: (
            studio.controller.request_frame()
            or (all(p.visible for p in plots.plots) and "track" in trajectories._handles)
        ),
        timeout=PAGE_TIMEOUT_S,
        what="the fusion plots and the GNSS track",
    )
    assert not diagnostics.ess_plot.visible and diagnostics.time_plot.visible
    offered = layers_offered_in_the_page(page, studio)  # fusion3d's: the fixes, and no particles
    assert {"map_cloud", "markers", "scored_cloud", "pose3d"} <= offered and not offered & {"particles", "map"}, offered

    # the track from 4 m above its start, on the ground with the other paths, with the markers hidden (their 0.25 m
    # spheres over the antenna's fixes hide what is under them): teal pixels, which go with the trajectories' layer
    show(studio, "markers", False)
    start = state.drawables["track"]["points"][:10].mean(axis=0)
    look_at(client, (start[0], start[1], 0.0), height=4.0, south=1.0)
    with_track = settled_pixels(page, tmp_path / "gnss_track.png")
    show(studio, "trajectories", False)
    without = settled_pixels(page, tmp_path / "gnss_track_hidden.png", unlike=with_track)
    show(studio, "trajectories", True)
    show(studio, "markers", True)
    teal = TrajectoryLayer.COLORS["track"]
    # lit lines render a little lighter: (0, 165, 200) is drawn (44, 180, 202)
    on, off = color_pixels(with_track, teal, tolerance=50), color_pixels(without, teal, tolerance=50)
    # the 0.12 m stripe's 2 cm edges beside the reference's 0.08 m one, seen from 4 m over several metres: hundreds
    assert on - off > 150, f"teal {off} -> {on} pixels of the GNSS track ({tmp_path})"

    # each plot in the page draws its series' colours in its own box
    sources = [color for _, color in SOURCES.values()]
    titles = (
        ("innovations", "innovations: d²/dof, log (gate dashed)", sources),
        ("accel", "accelerometer bias (m/s²)", list(AXIS_HEX)),
        ("gyro", "gyro bias (mrad/s)", list(AXIS_HEX)),
        ("since", "time since each correction (s, log)", sources),
    )
    for name, text, colors in titles:
        title = page.get_by_text(text, exact=True)
        plot = page.locator("div", has=title).filter(has=page.locator("canvas")).last
        wait_until(lambda plot=plot: plot.is_visible(), timeout=PAGE_TIMEOUT_S, what=f"the plot {text!r} in the page")
        plot.evaluate("e => e.scrollIntoView({block: 'center', behavior: 'instant'})")
        shot = tmp_path / f"plot_{name}.png"

        def drawn(plot=plot, shot=shot, colors=colors) -> bool:
            page.screenshot(path=str(shot), clip=plot.bounding_box())
            pixels = np.asarray(Image.open(shot).convert("RGB"))
            return all(color_pixels(pixels, hex_rgb(c)) > 30 for c in colors)

        wait_until(drawn, timeout=PAGE_TIMEOUT_S, what=f"the series of {text!r} drawn ({shot})")
    page.locator("div", has=page.get_by_text("innovations: d²/dof, log (gate dashed)", exact=True)).filter(
        has=page.locator("canvas")
    ).last.evaluate("e => e.scrollIntoView({block: 'start', behavior: 'instant'})")
    page.screenshot(path=str(tmp_path / "fusion3d_studio.png"))

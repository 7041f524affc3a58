"""A/B in a real browser (Debian's chromium, the bundled sample): B uploaded through the page's "Load B (YAML)"
button is drawn as a lime ghost over A, and the Diagnostics panel's error plot carries both sets' lines.

What the page did is read back from the server (the companion Session on the replay thread); what it shows is
read from screenshots by pixel counts of the two sets' colours (kept in pytest's tmp_path for a human).
"""

from __future__ import annotations

import numpy as np
import pytest
from browser_helpers import PAGE_TIMEOUT_S, REPLAY_TIMEOUT_S, canvas_pixels, on_replay, settled_pixels, wait_until
from PIL import Image

from app.studio.robot_layers import B_RGB
from prism_loc import params as P

pytestmark = pytest.mark.browser

A_POSITION_STROKE = (0x1E, 0x5A, 0xFF)  # the diagnostics panel's A position line


def near_count(pixels: np.ndarray, rgb, tolerance: int = 40) -> int:
    """Pixels within `tolerance` of a colour in every channel (a 2D canvas such as uPlot's draws colours as given)."""
    return int(np.count_nonzero(np.abs(pixels.astype(int) - np.asarray(rgb)).max(axis=-1) < tolerance))


def lime_pixels(pixels: np.ndarray) -> int:
    """Pixels of B's lime in the 3D view, by hue: the renderer's colour management shows B_RGB (140, 210, 0) as
    about (171, 210, 60) on lines and shades the particle arrows, so no one RGB value marks them. Lime is hue
    68-92 deg (B_RGB: 80 deg; the lines as drawn: 76 deg), saturated and bright; A's own colours lie elsewhere
    (the yellow estimate origin 60 deg, the green frame axis ~104 deg, the green reference path ~150 deg), save a
    hundred blended pixels where the estimate's yellow and green meet (measured: 108 before B)."""
    p = pixels.astype(float)
    high, low = p.max(axis=-1), p.min(axis=-1)
    red, green, blue = p[..., 0], p[..., 1], p[..., 2]
    saturation = (high - low) / np.maximum(high, 1.0)
    hue = np.where((high == green) & (high > low), 60.0 * (2.0 + (blue - red) / np.maximum(high - low, 1.0)), -1.0)
    return int(np.count_nonzero((hue >= 68.0) & (hue <= 92.0) & (saturation > 0.5) & (high > 150.0)))


def panel(studio, title):
    return next(p for p in studio.panels if p.title == title)


def look_down_at(client, xy, height: float) -> None:
    """Camera `height` m above xy (a little south, so the view has a defined up), looking at it."""
    client.camera.position = (float(xy[0]), float(xy[1]) - 0.3 * height, height)
    client.camera.look_at = (float(xy[0]), float(xy[1]), 0.0)


def test_b_uploaded_in_the_page_is_drawn_as_a_ghost_and_both_errors_are_plotted(viewer, served, tmp_path):
    _, studio, _, _ = served
    page, client = viewer.page, viewer.client
    controller = studio.controller
    pose = on_replay(studio, lambda s: s.seek(s.start + 20.0) or s.estimator.state().pose)
    look_down_at(client, pose[:2], height=7.0)
    before = settled_pixels(page, tmp_path / "a_only.png")
    lime_before = lime_pixels(before)
    assert lime_before < 300, f"{lime_before} lime pixels before any B"

    # B: the defaults with a likelihood field a quarter as wide and fewer particles, as a user would upload it
    b_file = tmp_path / "b.yaml"
    b_params = P.replace(type(studio.params)(), source="test", sigma_hit=0.05, max_particles=800)
    P.dump_yaml(b_params, b_file, backend="laser2d")
    page.get_by_text("A/B", exact=True).click()
    upload = panel(studio, "A/B").load
    page.locator(f'[id="file_upload_{upload._impl.uuid}"]').set_input_files(str(b_file))
    wait_until(
        lambda: on_replay(studio, lambda _s: controller.companion is not None),
        timeout=REPLAY_TIMEOUT_S,
        what="B loaded from the page",
    )
    a_time, b_time, loaded = on_replay(
        studio, lambda s: (s.time, controller.companion.session.time, controller.companion.session.params)
    )
    assert a_time == b_time and loaded == b_params

    controller.request_frame()
    with_b = settled_pixels(page, tmp_path / "with_b.png", unlike=before)
    lime = lime_pixels(with_b)
    # B's path (0.04 m wide, seen from 7 m), its ellipse and wedge and its particle arrows: 3799 pixels measured
    assert lime > 1000 and lime > 5 * lime_before, f"only {lime} lime pixels of B's ghost ({tmp_path})"

    title = page.get_by_text("error vs reference: A and B", exact=True)
    plot = page.locator("div", has=title).filter(has=page.locator("canvas")).last
    # paused: the plots refresh on frames, at most at 2 Hz
    wait_until(lambda: controller.request_frame() or plot.is_visible(), timeout=PAGE_TIMEOUT_S, what="the A/B plot")
    shot = tmp_path / "ab_error_plot.png"
    # below the fold: scrolled there at once (Playwright's own scroll waits for a "stable" box that a panel
    # under a software-rendered canvas never gives it), then shot by its box
    plot.evaluate("e => e.scrollIntoView({block: 'center', behavior: 'instant'})")
    lines: list[int] = []

    def both_lines_drawn() -> bool:  # uPlot's first draw may lag the mount
        page.screenshot(path=str(shot), clip=plot.bounding_box())
        pixels = np.asarray(Image.open(shot).convert("RGB"))
        lines[:] = [near_count(pixels, A_POSITION_STROKE), near_count(pixels, B_RGB)]
        return lines[0] > 50 and lines[1] > 50

    wait_until(both_lines_drawn, timeout=PAGE_TIMEOUT_S, what=f"A's and B's lines (> 50 px each) in {shot}")

    studio.ab.clear_b().result(REPLAY_TIMEOUT_S)
    controller.request_frame()
    after = settled_pixels(page, tmp_path / "cleared.png", unlike=with_b)
    assert lime_pixels(after) < 300, "B's ghost still drawn after Clear B"
    assert canvas_pixels(page, tmp_path / "last.png").std() > 20

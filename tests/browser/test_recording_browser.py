"""A recorded .html plays from file:// with every network request refused: the scene renders and time advances.

Debian's chromium (conftest.py's flags), one page. Every request that is not file:// or data: / blob: is
aborted and remembered, so a font, an HDRI or a CDN script the page tried to fetch fails the test by name.
Screenshots land in tests/browser/screenshots/ for a human to look at.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from browser_helpers import PAGE_TIMEOUT_S, new_page, wait_until
from conftest import VIEWPORT

from app.entry import main

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_MAP, SAMPLE_LOG = ROOT / "maps/sample/map.yaml", ROOT / "maps/sample/drive.mcap"
SHOTS = Path(__file__).parent / "screenshots"
LOCAL = ("file:", "data:", "blob:", "about:")


@pytest.fixture(scope="module")
def demo_html(tmp_path_factory) -> Path:
    if not SAMPLE_LOG.exists():
        pytest.skip("the bundled sample is not in this checkout")
    out = tmp_path_factory.mktemp("demo")
    argv = ["record", "--map", str(SAMPLE_MAP), "--log", str(SAMPLE_LOG), "--end", "20", "--out", str(out)]
    assert main(argv) == 0
    return out / "drive.html"


def player_pixels(page, name: str) -> np.ndarray:
    """Screenshot of the player iframe (saved under SHOTS) as an (H, W, 3) array."""
    from PIL import Image

    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / name
    page.locator("#player").screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB"))


def test_the_recorded_html_renders_and_plays_offline(chromium, demo_html):
    page = new_page(chromium, viewport=VIEWPORT)
    refused: list[str] = []

    def only_local(route) -> None:
        url = route.request.url
        if url.startswith(LOCAL):
            route.continue_()
        else:
            refused.append(url)
            route.abort()

    page.route("**/*", only_local)
    try:
        page.goto(demo_html.as_uri())
        assert page.title().startswith("prism_loc")
        assert page.locator("table tbody tr").count() > 10  # the parameters table
        player = page.frame_locator("#player")
        # the 3D canvas at its real size, and the player's time readout (its hidden slider value, s)
        player.locator("canvas").first.wait_for(state="visible", timeout=int(1e3 * PAGE_TIMEOUT_S))
        frame = page.frames[1]
        frame.wait_for_function(
            "() => [...document.querySelectorAll('canvas')].some(c => c.clientWidth > 300 && c.clientHeight > 300)",
            timeout=int(1e3 * PAGE_TIMEOUT_S),
        )
        readout = "() => Number((document.querySelector('input[type=hidden]') || {value: 'NaN'}).value)"
        frame.wait_for_function(f"() => ({readout})() > 0", timeout=int(1e3 * PAGE_TIMEOUT_S))  # playback started
        first_time = frame.evaluate(readout)
        # the scene is drawn: the occupancy map's white free space and dark walls over the grey background
        wait_until(
            lambda: _drawn(player_pixels(page, "recording_first.png")),
            timeout=PAGE_TIMEOUT_S,
            what="the map to be drawn",
        )
        first = player_pixels(page, "recording_first.png")
        frame.wait_for_function(
            f"t => ({readout})() >= t", arg=first_time + 2.0, timeout=int(1e3 * PAGE_TIMEOUT_S)
        )  # 2 s of log later
        changed: list[np.ndarray] = []

        def view_changed() -> bool:
            pixels = player_pixels(page, "recording_later.png")
            if np.mean(np.any(np.abs(pixels.astype(int) - first.astype(int)) > 30, axis=2)) > 1e-4:
                changed.append(pixels)
            return bool(changed)

        wait_until(view_changed, timeout=PAGE_TIMEOUT_S, what="the view to change as it plays")
        later = changed[0]
        assert _drawn(later)
        assert refused == [], f"the page tried the network: {refused[:5]}"
    finally:
        page.close()


def _drawn(pixels: np.ndarray) -> bool:
    """Both a large light area (free space) and dark pixels (walls): not a blank or single-colour canvas."""
    grey = pixels.mean(axis=2)
    return bool(np.mean(grey > 240) > 0.05 and np.mean(grey < 60) > 0.005 and pixels.std() > 20)

"""Browser fixtures: Debian's chromium driven by Playwright's sync API, and a studio served in-process.

Never `playwright install`: the system chromium at /usr/bin/chromium renders WebGL headless with
swiftshader. The studio runs on a free port on 127.0.0.1 over a short simulated drive, so the scene is
small on 2 cores.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: sim_fixtures
from browser_helpers import PAGE_TIMEOUT_S, REPLAY_TIMEOUT_S, free_port, new_page, wait_for_the_studio, wait_until  # noqa: E402
from sim_fixtures import make_sim_world  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
VIEWPORT = {"width": 1280, "height": 800}


@pytest.fixture(scope="session")
def chromium():
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found (.ci/install_browser.sh installs it)")
    playwright_api = pytest.importorskip("playwright.sync_api")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(server, studio, url, source) on the bundled sample (else a 20 s simulated drive), paused at the start."""
    from app.studio.data_roots import DataRoots
    from app.studio.server import SAMPLE_LOG, SAMPLE_MAP, start_studio
    from app.studio.studio import Source

    if SAMPLE_LOG.exists() and SAMPLE_MAP.exists():
        source = Source(log_path=str(SAMPLE_LOG), map_path=str(SAMPLE_MAP))
    else:
        world = make_sim_world(tmp_path_factory, duration=20.0)
        source = Source(log_path=str(world.log_path), map_path=str(world.map_yaml))
    # started as `studio --data-root <the sample's folder>`: no --log, no --params; the page's Data menu lists it
    server, studio = start_studio("127.0.0.1", free_port(), None, data_roots=DataRoots.around(source))
    studio.open(source).result(REPLAY_TIMEOUT_S)
    yield server, studio, studio.url, source  # the link with the token, as the user gets it
    studio.close()
    server.stop()


@dataclass
class Viewer:
    page: Any  # playwright Page
    client: Any  # its viser ClientHandle (camera control)


@pytest.fixture(scope="module")
def viewer(chromium, served):
    """One page for the module (a page load costs seconds of software WebGL on 2 cores)."""
    server, studio, url, _ = served
    before = set(server.get_clients())
    page = new_page(chromium, viewport=VIEWPORT)
    page.goto(url)
    new = wait_until(lambda: set(server.get_clients()) - before, timeout=PAGE_TIMEOUT_S, what="the page to connect")
    wait_for_the_studio(page, studio)
    yield Viewer(page, server.get_clients()[max(new)])
    page.close()

"""Helpers of the browser tests (a module of its own: two conftest.py files cannot both be imported by name)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
from polling import wait_until  # noqa: F401  (the browser tests take it from here)

# Bounds, not paces: how long a test waits for the replay thread or the page before it fails. On a loaded 2-core
# machine a seek on a 3D backend replays seconds of log at ~7 s per log second (fusion3d on the 3D sample, measured
# under a load of 8), and numba's first compile of the NDT kernels in a fresh checkout takes minutes; a test waits
# for the state it needs, however long that takes within these bounds, and asks for as little replay as it can.
REPLAY_TIMEOUT_S = 600.0
PAGE_TIMEOUT_S = 180.0  # software WebGL drawing a change, a GUI element mounting


def on_replay(studio, action, timeout: float = REPLAY_TIMEOUT_S):
    """`action(session)` run on the studio's replay thread, its result once it is done (within `timeout`)."""
    return studio.controller.call(action, timeout=timeout)


def new_page(browser, **options):
    """A page whose every wait (screenshot, click, locator) is bounded by PAGE_TIMEOUT_S, not Playwright's 30 s: a
    screenshot of software WebGL on a loaded machine took longer than that."""
    page = browser.new_page(**options)
    page.set_default_timeout(1e3 * PAGE_TIMEOUT_S)
    return page


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def canvas_pixels(page, path: Path) -> np.ndarray:
    """Screenshot (saved to `path` for a human to look at) as an (H, W, 3) array of the 3D view."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path))
    image = np.asarray(Image.open(path).convert("RGB"))
    return image[:, : int(0.68 * image.shape[1])]  # left of the control panel


def settled_pixels(page, path: Path, unlike: np.ndarray | None = None, timeout: float = PAGE_TIMEOUT_S) -> np.ndarray:
    """The 3D view once it has stopped changing (and, given `unlike`, once it differs from that view).

    Waits on what the page shows, not on a fixed time: on a loaded 2-core machine software WebGL may take
    seconds to draw a change, and a fixed wait either wastes time or screenshots the frame before it.
    """
    deadline = time.monotonic() + timeout
    previous = canvas_pixels(page, path)
    while time.monotonic() < deadline:
        page.wait_for_timeout(250)  # one poll interval, not a guess at how long drawing takes
        current = canvas_pixels(page, path)
        changed = unlike is None or np.any(np.abs(current.astype(int) - unlike.astype(int)) > 30)
        if changed and np.array_equal(current, previous):
            return current
        previous = current
    raise AssertionError(f"the view did not settle{' into a change' if unlike is not None else ''} in {timeout} s")


def wait_for_the_studio(page, studio, timeout_ms: int = int(1e3 * PAGE_TIMEOUT_S)) -> None:
    """The page is up: a canvas with a real size (not the 0 x 0 one mounted first) and the GUI's play button."""
    page.wait_for_function(
        "() => [...document.querySelectorAll('canvas')].some(c => c.clientWidth > 300 && c.clientHeight > 300)",
        timeout=timeout_ms,
    )
    play = next(p for p in studio.panels if p.title == "Replay").play
    page.locator(f'[id="{play._impl.uuid}"]').wait_for(state="visible", timeout=timeout_ms)
    # the studio's toasts ("Opened ...", "Initial pose ...") come and go over the 3D view on their own clock:
    # pixel comparisons between two screenshots must not see them
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")


def layers_offered_in_the_page(page, studio) -> set[str]:
    """The keys of the layers whose checkbox the page shows, with the Layers folder (collapsed at first) open."""
    boxes = {key: page.locator(f'[id="{box._impl.uuid}"]') for key, box in studio.layer_menu.boxes.items()}
    if not any(box.is_visible() for box in boxes.values()):
        page.get_by_text("Layers", exact=True).click()
    wait_until(lambda: any(b.is_visible() for b in boxes.values()), timeout=PAGE_TIMEOUT_S, what="the Layers folder")
    return {key for key, box in boxes.items() if box.is_visible()}

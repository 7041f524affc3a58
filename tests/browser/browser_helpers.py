"""Helpers of the browser tests (a module of its own: two conftest.py files cannot both be imported by name)."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
from polling import wait_until  # noqa: F401  (the browser tests take it from here)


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

"""Base of the GUI panels, and the guard that tells the user's edits from the app's own.

viser calls a handle's `on_update` synchronously whenever Python assigns its value, on the assigning
thread. The renderer assigns values every frame (the timeline slider follows the replay) and the tuning
panel assigns them when a YAML file is loaded, so callbacks must ignore those. A thread-local flag,
set only around the app's own assignments, does it without guessing from event fields.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.studio.frame import Frame
    from app.studio.studio import Studio

_local = threading.local()


@contextlib.contextmanager
def quietly() -> Iterator[None]:
    """Assign GUI values inside this block without their callbacks acting on them."""
    previous = getattr(_local, "quiet", False)
    _local.quiet = True
    try:
        yield
    finally:
        _local.quiet = previous


def is_quiet() -> bool:
    return getattr(_local, "quiet", False)


def user_callback(fn: Any) -> Any:
    """Wrap an `on_update` / `on_click` callback so it runs only for the user's changes."""

    def wrapper(event: Any) -> None:
        if not is_quiet():
            fn(event)

    wrapper.__name__ = getattr(fn, "__name__", "callback")
    return wrapper


class Panel:
    """A GUI folder built once in `__init__` (one function per panel) and refreshed by `update(frame)`."""

    title: str = ""
    expand_by_default: bool = True

    def __init__(self, studio: Studio) -> None:
        self.studio = studio
        self.gui = studio.server.gui

    def update(self, frame: Frame) -> None:
        """Refresh displayed values; called inside the renderer's `quietly()` block."""

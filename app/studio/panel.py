"""Base of the GUI panels, and the guard around every callback the page can trigger.

viser calls a handle's `on_update` synchronously whenever Python assigns its value, on the assigning
thread. The renderer assigns values every frame (the timeline slider follows the replay) and the tuning
panel assigns them when a YAML file is loaded, so callbacks must ignore those. A thread-local flag,
set only around the app's own assignments, does it without guessing from event fields.

What a page sends is input like a file's: viser casts it to the control's type but checks nothing else
(a slider's value may be NaN or outside its range, a dropdown's any string). `user_callback` checks the
value against the control's own declaration (`client_values.check_control`) before the callback sees
it, and a callback's UserError (or any failure) is shown to the user instead of escaping into viser.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from app.studio.client_values import check_control
from prism_loc.errors import UserError

if TYPE_CHECKING:
    from app.studio.actions import StudioActions
    from app.studio.frame import Frame

_local = threading.local()
_log = logging.getLogger("prism_loc.studio")


def _log_error(message: str) -> None:
    _log.warning("%s", message)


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


def user_callback(fn: Any, on_error: Callable[[str], None] = _log_error) -> Any:
    """Wrap an `on_update` / `on_click` callback: only the user's changes, checked values, errors to `on_error`."""

    def wrapper(event: Any) -> None:
        if is_quiet():
            return
        try:
            check_control(getattr(event, "target", None))
            fn(event)
        except UserError as exc:
            on_error(str(exc))
        except Exception as exc:  # a bug must not take viser's event loop down; say what failed
            _log.exception("studio callback %s failed", getattr(fn, "__name__", "?"))
            on_error(f"internal error in {getattr(fn, '__name__', 'a control')}: {type(exc).__name__}: {exc}")

    wrapper.__name__ = getattr(fn, "__name__", "callback")
    return wrapper


class Panel:
    """A GUI folder built once in `__init__` (one function per panel) and refreshed by `update(frame)`."""

    title: str = ""
    expand_by_default: bool = True
    modes: tuple[str, ...] = ("replay", "live")  # the sources it is shown for (`Source.mode`)

    def __init__(self, studio: StudioActions) -> None:
        self.studio = studio
        self.gui = studio.server.gui

    def callback(self, fn: Any) -> Any:
        """`fn` as a control's callback: the user's edits only, values checked, errors shown in the page."""
        return user_callback(fn, on_error=self.studio.show_error)

    def update(self, frame: Frame) -> None:
        """Refresh displayed values; called inside the renderer's `quietly()` block."""

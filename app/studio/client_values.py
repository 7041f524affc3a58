"""A control's value as the page sent it, checked against the control's own declaration.

viser casts an incoming value to the type the control holds (`float("nan")` passes) and checks nothing
else, so a page can set a slider to NaN or beyond its range, a dropdown to a string it never offered, a
text box to megabytes. Each kind is checked here by what its handle declares (min, max, options), so the
check needs no knowledge of what the control means.
"""

from __future__ import annotations

import math
from typing import Any

from prism_loc.errors import UserError

MAX_TEXT_CHARS = 1000  # a frame id or topic name; nothing the studio takes as text is longer
MAX_UPLOAD_NAME_CHARS = 1000


def _label(handle: Any) -> str:
    return str(getattr(handle, "label", "") or type(handle).__name__)


def _check_number(handle: Any, value: Any) -> None:
    label = _label(handle)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{label}: expected a number, got {type(value).__name__}")
    if not math.isfinite(float(value)):
        raise UserError(f"{label}: expected a finite number, got {value}")
    low, high = getattr(handle, "min", None), getattr(handle, "max", None)
    if low is not None and value < low or high is not None and value > high:
        raise UserError(f"{label}: {value} is outside {low} .. {high}")


def check_control(handle: Any) -> None:
    """UserError naming the control unless its current value is one it could have been set to."""
    if handle is None:
        return
    kind = type(handle).__name__
    if kind in ("GuiButtonHandle", "GuiFolderHandle", "GuiMarkdownHandle"):
        return
    value = getattr(handle, "value", None)
    label = _label(handle)
    if kind in ("GuiSliderHandle", "GuiNumberHandle"):
        _check_number(handle, value)
    elif kind in ("GuiDropdownHandle", "GuiButtonGroupHandle"):
        if value not in tuple(handle.options):
            raise UserError(f"{label}: {str(value)[:80]!r} is not one of its choices")
    elif kind == "GuiCheckboxHandle":
        if not isinstance(value, bool):
            raise UserError(f"{label}: expected true or false")
    elif kind == "GuiTextHandle":
        if not isinstance(value, str) or len(value) > MAX_TEXT_CHARS or not value.isprintable():
            raise UserError(f"{label}: expected printable text of at most {MAX_TEXT_CHARS} characters")
    elif kind == "GuiUploadButtonHandle":
        name = getattr(value, "name", "")
        if not isinstance(name, str) or len(name) > MAX_UPLOAD_NAME_CHARS:
            raise UserError(f"{label}: the uploaded file's name is not a file name")
        if not isinstance(getattr(value, "content", b""), bytes):
            raise UserError(f"{label}: the upload carries no file content")


def value_of(handle: Any) -> Any:
    """The control's value once checked: for callbacks that read a control other than the one clicked."""
    check_control(handle)
    return handle.value

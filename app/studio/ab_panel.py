"""The A/B panel: a second parameter set (B) beside the one in effect (A), on the same replay from the same seed.

"Load B (YAML)" uploads a parameter file (ours or nav2's; the page never names a server path), "B = copy of A"
starts B from A's parameters now. B is drawn as a lime ghost (`robot_layers.Ghost*`), its errors join A's on the
Diagnostics panel's plot, and the table here puts both sets' diagnostics side by side. "Swap" exchanges A and B,
"Adopt B" makes B's run A's and clears B. The actions are `studio.ab` (`app.studio.ab_session.ABCompare`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio.ab_session import differences
from app.studio.frame import Frame, errors_against_reference
from app.studio.panel import Panel

NO_B = "No B loaded: load a parameter file as B, or start B as a copy of A, to run both on this replay."
MAX_CELL_CHARS = 48
MAX_DIFFERENCES = 6


def _last_finite(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite[-1]) if len(finite) else None


def _mean_finite(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(np.mean(finite)) if len(finite) else None


def _cell(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    text = str(value).replace("|", "/").replace("\n", " ")
    return text if len(text) <= MAX_CELL_CHARS else text[: MAX_CELL_CHARS - 1] + "…"


def frame_rows(frame: Frame, reference: np.ndarray) -> dict[str, Any]:
    """label -> value of one set's frame: level, message, errors against `reference`, particles, update time,
    then the diagnostic status's values as published."""
    history = frame.history or {}
    rows: dict[str, Any] = {}
    status = frame.diagnostic
    rows["level"] = None if status is None else status.level
    rows["message"] = None if status is None else status.message
    if len(reference) >= 2 and len(history.get("t", ())):
        errors = errors_against_reference(history, reference)
        rows["position error now (m)"] = _last_finite(errors["position_error"])
        rows["position error mean (m)"] = _mean_finite(errors["position_error"])
        rows["yaw error now (rad)"] = _last_finite(errors["yaw_error"])
    particles = frame.state.particles
    rows["particles"] = None if particles is None else len(particles)
    update_ms = history.get("update_ms")
    rows["update time median (ms)"] = float(np.median(update_ms)) if update_ms is not None and len(update_ms) else None
    if status is not None:
        rows.update(status.values)
    return rows


def side_by_side_markdown(a: Frame, b: Frame) -> str:
    """A | B table of `frame_rows`, in A's order (B's extra rows after)."""
    a_rows, b_rows = frame_rows(a, a.reference_path), frame_rows(b, a.reference_path)  # one log: A's reference
    labels = [*a_rows, *(k for k in b_rows if k not in a_rows)]
    lines = ["| | A | B |", "|---|---|---|"]
    lines += [f"| {label} | {_cell(a_rows.get(label))} | {_cell(b_rows.get(label))} |" for label in labels]
    return "\n".join(lines)


def status_line(a: Frame, b: Frame | None) -> str:
    if b is None:
        return NO_B
    changed = differences(a.params, b.params)
    if not changed:
        what = "the same parameters as A"
    else:
        more = f" (+{len(changed) - MAX_DIFFERENCES} more)" if len(changed) > MAX_DIFFERENCES else ""
        what = f"differs from A in {'; '.join(changed[:MAX_DIFFERENCES])}{more}"
    return f"**B** (lime): {b.label}, {what}"


class ABPanel(Panel):
    title = "A/B"
    modes = ("replay",)  # B is a second replay of the same log
    expand_by_default = False

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title, expand_by_default=self.expand_by_default):
            self.status = gui.add_markdown(NO_B)
            self.load = gui.add_upload_button(
                "Load B (YAML)", icon="upload", mime_type="*/*",
                hint="A parameter file from this computer (ours or nav2's) to run as B beside the set in effect (A)",
            )  # fmt: skip
            self.copy = gui.add_button(
                "B = copy of A", icon="copy", hint="B starts with the parameters A runs with now"
            )
            self.swap = gui.add_button(
                "Swap", icon="arrows-exchange", hint="B becomes A and A becomes B", visible=False
            )
            self.adopt = gui.add_button(
                "Adopt B", icon="check", hint="A takes B's parameters (and its run so far); B is cleared", visible=False
            )
            self.clear = gui.add_button("Clear B", icon="x", hint="Stop running B; A runs alone", visible=False)
            self.table = gui.add_markdown("", visible=False)
        ab = studio.ab
        self.load.on_upload(self.callback(lambda e: ab.load_b_bytes(e.target.value.name, e.target.value.content)))
        self.copy.on_click(self.callback(lambda _e: ab.copy_a_to_b()))
        self.swap.on_click(self.callback(lambda _e: ab.swap()))
        self.adopt.on_click(self.callback(lambda _e: ab.adopt_b()))
        self.clear.on_click(self.callback(lambda _e: ab.clear_b()))
        self._shown: tuple[bool, str, str] = (False, NO_B, "")

    def update(self, frame: Frame) -> None:
        b = frame.b
        shown = (b is not None, status_line(frame, b), "" if b is None else side_by_side_markdown(frame, b))
        if shown == self._shown:
            return  # markdown resends on assignment: only when it changes
        if shown[0] != self._shown[0]:
            for handle in (self.swap, self.adopt, self.clear, self.table):
                handle.visible = shown[0]
        self._shown = shown
        self.status.content, self.table.content = shown[1], shown[2]

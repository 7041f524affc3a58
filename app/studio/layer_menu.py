"""The layers a backend draws: the Layers folder's checkboxes and the legend, both limited to what is offered.

A layer is offered when the frame gives it something to draw (`Layer.offered`: what the backend returned, or
declared in `frame.capabilities`), never because of which backend is open: laser2d's page has no "NDT voxels",
ndt3d's no "Occupancy map", and the "B:" layers come and go with a B. Once offered, a layer stays offered for
the session (its `sticky`), so a checkbox does not flicker while, say, relocalization candidates come and go.

The legend is the rows of the offered layers that are shown and have something on screen now (`Layer.legend_rows`,
built from their colour constants, so it cannot drift from what is drawn; no "2-sigma" row before a pose, no
likelihood-field row while that layer is off), shown as the side panel's first folder (open) in the studio and as the list of a
recording's page (`legend_html`), so an ndt3d recording explains a map cloud, not an occupancy grid.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Iterable
from typing import Any

from app.studio.frame import Frame
from app.studio.layers import LegendRow
from app.studio.panel import Panel, user_callback


def legend_rows(layers: Iterable[Any], frame: Frame) -> list[LegendRow]:
    """The rows of these layers in drawing order, each meaning once (the 6-DoF axes and the planar frame's agree)."""
    rows: dict[str, LegendRow] = {}
    for layer in layers:
        for colors, text in layer.legend_rows(frame):
            rows.setdefault(text, (tuple(colors), text))
    return list(rows.values())


def _css(rgb: tuple[int, int, int]) -> str:
    return "rgb({},{},{})".format(*rgb)


def legend_markdown(rows: list[LegendRow]) -> str:
    """The studio's legend: a coloured square per swatch, then the meaning, one row per line."""
    if not rows:
        return "Nothing drawn yet."
    lines = (
        "".join(f"<span style='color:{_css(c)}'>■</span>" for c in colors) + f" {html.escape(text)}"
        for colors, text in rows
    )
    return "<br>".join(lines)


def legend_html(rows: list[LegendRow]) -> str:
    """A recording's legend: `<li>` items with a swatch each (a gradient for a ramp), for static/demo.html."""
    items = []
    for colors, text in rows:
        fill = _css(colors[0]) if len(colors) == 1 else f"linear-gradient(90deg,{','.join(map(_css, colors))})"
        items.append(f'<li><span class="swatch" style="background:{fill}"></span>{html.escape(text)}</li>')
    return "\n        ".join(items)


class LayerOffer:
    """Which layers are offered in the session so far: `update(frame)` after each frame, `reset()` on a new one."""

    def __init__(self, layers: list[Any]) -> None:
        self.layers = layers
        self._seen: set[str] = set()
        self.offered: list[Any] = []

    def reset(self) -> None:
        self._seen.clear()

    def update(self, frame: Frame) -> list[Any]:
        offered = []
        for layer in self.layers:
            if layer.offered(frame):
                if layer.sticky:
                    self._seen.add(layer.key)
                offered.append(layer)
            elif layer.sticky and layer.key in self._seen:
                offered.append(layer)
        self.offered = offered
        return offered


class LayerMenu(LayerOffer):
    """The Layers folder: one checkbox per layer, visible only while the layer is offered."""

    def __init__(self, gui: Any, layers: list[Any], on_toggle: Callable[[Any, bool], None], on_error: Any) -> None:
        super().__init__(layers)
        self.boxes: dict[str, Any] = {}
        self._shown: tuple[str, ...] | None = None
        with gui.add_folder("Layers", expand_by_default=False):
            for layer in layers:
                box = gui.add_checkbox(layer.label, layer.default_visible, visible=False)
                box.on_update(user_callback(lambda e, layer=layer: on_toggle(layer, bool(e.target.value)), on_error))
                self.boxes[layer.key] = box

    def update(self, frame: Frame) -> list[Any]:
        offered = super().update(frame)
        keys = tuple(layer.key for layer in offered)
        if keys != self._shown:  # a GUI property sent on assignment: only when the set changes
            self._shown = keys
            for key, box in self.boxes.items():
                box.visible = key in keys
        return offered


class LegendPanel(Panel):
    """The legend, first in the side panel and open: what each colour of the layers offered now means."""

    title = "Legend"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        with self.gui.add_folder(self.title, expand_by_default=True):
            self.text = self.gui.add_markdown(legend_markdown([]))
        self._content = ""

    def update(self, frame: Frame) -> None:
        menu = getattr(self.studio, "layer_menu", None)
        if menu is None:
            return
        content = legend_markdown(legend_rows(menu.offered, frame))
        if content != self._content:  # markdown resends on assignment
            self._content = self.text.content = content

"""Scene layers drawn on the ground plane: the occupancy map, the metric grid and the likelihood view.

A layer owns its scene handles (created on first use) and exposes `update(frame)` and `visible`,
like viser's `ViserUrdf.update_cfg`. The registry in `app/studio/registry.py` lists them; the Layers
folder gets one checkbox per layer.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from app.studio import drawing
from app.studio.frame import Frame

GRID_CELL_M = 1.0  # metric grid: 1 m cells, 5 m sections
GRID_SECTION_M = 5.0


# A legend row: the swatches' colours (RGB; several: a ramp, low to high) and what they mean.
LegendRow = tuple[tuple[tuple[int, int, int], ...], str]
AXES_RGB = ((220, 30, 30), (30, 180, 30), (30, 60, 230))  # a viser frame's x, y, z axes, as they look lit


def rgb(color: Any) -> tuple[int, int, int]:
    """A colour constant (tuple or array, float or int) as an (r, g, b) tuple of ints, for the legend."""
    return tuple(int(round(float(c))) for c in color)


class Layer:
    """Base: a named group of scene nodes under `/<key>` that can be hidden as a whole.

    `offered(frame)`: whether the frame gives the layer anything to draw, judged from what the backend returned
    (and, where it cannot be seen yet, what it declares: `frame.capabilities`), never from which backend it is;
    the Layers folder and the legend show only the layers offered. `legend`: the rows of the legend for it.
    """

    key: ClassVar[str]
    label: ClassVar[str]
    default_visible: ClassVar[bool] = True
    legend: ClassVar[tuple[LegendRow, ...]] = ()
    sticky: ClassVar[bool] = True  # once offered, kept for the session (candidates come and go with a search)

    def offered(self, frame: Frame) -> bool:
        return True

    def shows(self, frame: Frame) -> bool:
        """Whether the frame has something of this layer on screen now (the legend explains only that)."""
        return self.offered(frame)

    def legend_rows(self, frame: Frame) -> tuple[LegendRow, ...]:
        return self.legend if self.visible and self.shows(frame) else ()

    def __init__(self, server: Any) -> None:
        self.server = server
        self.scene = server.scene
        self._visible = self.default_visible
        self._handles: dict[str, Any] = {}

    @property
    def visible(self) -> bool:
        return self._visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._visible = bool(value)
        for handle in self._handles.values():
            handle.visible = self._visible

    def update(self, frame: Frame) -> None:
        raise NotImplementedError

    def _keep(self, name: str, handle: Any) -> Any:
        """Remember a (re)created handle; viser already replaced the older node of the same scene name."""
        handle.visible = self._visible
        self._handles[name] = handle
        return handle

    def _segments(self, name: str, segments: np.ndarray, color: tuple[int, int, int], thickness: float) -> Any:
        """Line segments (K, 2, 3) under `/<key>/<name>`: updated in place, re-created when K changes."""
        handle = self._handles.get(name)
        if handle is None or len(handle.points) != len(segments):
            handle = self.scene.add_line_segments(f"/{self.key}/{name}", segments, color, thickness=thickness)
            return self._keep(name, handle)
        handle.points = segments
        return handle

    def _drop(self, name: str) -> None:
        handle = self._handles.pop(name, None)
        if handle is not None:
            handle.remove()


class StaticGridLayer(Layer):
    """A layer drawn from the map alone: `draw(grid)` runs only when the grid object changes (or on showing)."""

    lazy: ClassVar[bool] = False  # True: skip the work while hidden, draw when first shown

    def offered(self, frame: Frame) -> bool:
        return frame.grid is not None

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._grid = None
        self._drawn_for = None

    @Layer.visible.setter
    def visible(self, value: bool) -> None:
        Layer.visible.fset(self, value)
        if value:
            self._redraw()

    def update(self, frame: Frame) -> None:
        self._grid = frame.grid
        self._redraw()

    def _drawn_from(self) -> Any:
        """The object whose change calls for a redraw (None: nothing to draw)."""
        return self._grid

    def _redraw(self) -> None:
        source = self._drawn_from()
        if source is self._drawn_for or (self.lazy and not self.visible):
            return
        self._drawn_for = source
        if source is None:
            for name in list(self._handles):
                self._drop(name)
        else:
            self.draw(self._grid)  # the new nodes replace the old ones of the same names

    def draw(self, grid: Any) -> None:
        raise NotImplementedError

    def _ground_image(self, name: str, grid: Any, image: np.ndarray, width_m: float, height_m: float, z: float) -> Any:
        """An image lying on the map, centred over it. PNG keeps one-cell walls sharp (JPEG blurs them);
        shadows off so particles do not darken the map."""
        position, wxyz = drawing.grid_center_pose(grid, width_m, height_m)
        handle = self.scene.add_image(
            f"/{self.key}/{name}",
            image,
            width_m,
            height_m,
            format="png",
            cast_shadow=False,
            receive_shadow=False,
            position=position + np.array([0.0, 0.0, z]),
            wxyz=wxyz,
        )
        return self._keep(name, handle)


class MapLayer(StaticGridLayer):
    """The occupancy grid as one texture on z = 0."""

    key = "map"
    label = "Occupancy map"
    legend = (
        ((rgb(drawing.FREE_RGB),), "free"),
        ((rgb(drawing.OCCUPIED_RGB),), "occupied"),
        ((rgb(drawing.UNKNOWN_RGB),), "unknown"),
    )
    texture_shape: tuple[int, int] = (0, 0)

    def draw(self, grid: Any) -> None:
        image, width_m, height_m = drawing.occupancy_texture(grid)
        self.texture_shape = image.shape[:2]
        self._ground_image("image", grid, image, width_m, height_m, z=-0.002)


class MetricGridLayer(StaticGridLayer):
    """A 1 m / 5 m grid over the map's extent, just above it."""

    key = "grid"
    label = "Metric grid"

    def draw(self, grid: Any) -> None:
        width_m, height_m = grid.extent
        # Centre on a multiple of the section size so the lines land on whole metres of the map frame.
        cx, cy = grid.origin[0] + width_m / 2, grid.origin[1] + height_m / 2
        size = GRID_SECTION_M * np.ceil(max(width_m, height_m) / GRID_SECTION_M + 1)
        handle = self.scene.add_grid(
            f"/{self.key}/grid",
            width=float(size),
            height=float(size),
            plane="xy",
            cell_size=GRID_CELL_M,
            section_size=GRID_SECTION_M,
            cell_color=(190, 200, 215),
            section_color=(120, 135, 160),
            shadow_opacity=0.0,
            position=(
                float(np.round(cx / GRID_SECTION_M) * GRID_SECTION_M),
                float(np.round(cy / GRID_SECTION_M) * GRID_SECTION_M),
                -0.01,  # under the map image (z = -0.002): the map reads as one surface, the grid shows around it
            ),
        )
        self._keep("grid", handle)


class LikelihoodFieldLayer(StaticGridLayer):
    """The estimator's measurement field (for laser2d exp(-d^2 / 2 sigma_hit^2)) over the map, off by default.

    Redrawn when the estimator hands over a new field (a sensor parameter changed), not every frame.
    """

    key = "likelihood"
    label = "Likelihood field"
    default_visible = False
    legend = ((((255, 120, 0), (255, 0, 0)), "likelihood field, low to high"),)  # likelihood_image's ramp
    lazy = True  # colouring a 4000 x 4000 field costs ~1 s: only when shown

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._field = None

    def update(self, frame: Frame) -> None:
        self._field = frame.measurement_field if frame.grid is not None else None
        super().update(frame)

    def offered(self, frame: Frame) -> bool:
        return frame.grid is not None and frame.measurement_field is not None

    def _drawn_from(self) -> Any:
        return self._field

    def draw(self, grid: Any) -> None:
        image, width_m, height_m = drawing.likelihood_image(self._field, grid.resolution)
        self._ground_image("image", grid, image, width_m, height_m, z=0.004)

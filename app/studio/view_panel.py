"""The view: top-down (RViz's TopDownOrtho) or orbit, fit the map, follow the robot (the legend is its own panel).

Camera placements are computed in `app/studio/camera.py`; this panel applies them to every connected browser
(viser's cameras are per client) and, when following, moves each camera with the estimate every frame while
keeping the user's zoom and angle. Each browser's camera reports its moves: the height the view shows sizes the
particles and the robot (`marker_size`), from the camera moved last (the scene is one for every browser).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from app.studio import camera
from app.studio.frame import Frame
from app.studio.marker_size import view_height_m
from app.studio.panel import Panel

TOP_DOWN, ORBIT = "top-down", "orbit"


class ViewPanel(Panel):
    title = "View"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title, expand_by_default=False):
            self.mode = gui.add_dropdown(
                "Camera", (TOP_DOWN, ORBIT), initial_value=TOP_DOWN, hint="Top-down like RViz's TopDownOrtho, or orbit"
            )
            self.fit = gui.add_button("Fit map", icon="arrows-maximize", hint="Show the whole map")
            self.follow = gui.add_checkbox("Follow robot", False, hint="Keep the estimate at the centre of the view")
        self.mode.on_update(self.callback(lambda _e: self.fit_map()))
        self.fit.on_click(self.callback(lambda _e: self.fit_map()))
        self._world: Any = None
        studio.server.on_client_connect(self._watch_camera)

    def _watch_camera(self, client: Any) -> None:
        client.camera.on_update(self._camera_moved)

    def _camera_moved(self, cam: Any) -> None:
        """viser's camera callback (a thread of its pool): the new view's height, posted as a setting."""
        self.studio.set_view_height(view_height_m(cam.position, cam.look_at, cam.fov))

    def view_for(self, world: Any) -> camera.View | None:
        extent = camera.extent_of(world)
        if extent is None:
            return None
        centre, size = extent
        return camera.top_down(centre, size) if self.mode.value == TOP_DOWN else camera.orbit(centre, size)

    def fit_map(self, world: Any = None) -> camera.View | None:
        """Frame the whole map in every browser (and for browsers that connect later)."""
        view = self.view_for(world if world is not None else self._world)
        if view is None:
            return None
        server = self.studio.server
        server.initial_camera.position, server.initial_camera.look_at = view.position, view.look_at
        server.initial_camera.fov = view.fov
        for client in server.get_clients().values():
            client.camera.position, client.camera.look_at, client.camera.fov = view.position, view.look_at, view.fov
        return view

    def on_map(self, world: Any) -> None:
        """A new map opened: top-down on a 2D grid, orbit on a 3D cloud, and frame it."""
        self._world = world
        self.mode.value = TOP_DOWN if hasattr(world, "extent") else ORBIT  # quietly: the studio calls it so
        self.fit_map(world)

    def update(self, frame: Frame) -> None:
        if frame.grid is not None:
            self._world = frame.grid
        elif getattr(frame, "map_cloud", None) is not None and not hasattr(self._world, "xyz"):
            self._world = SimpleNamespace(xyz=frame.map_cloud)
        if not self.follow.value or frame.state.pose is None:
            return
        pose = np.asarray(frame.state.pose, dtype=float)
        z = 0.0 if frame.state.position is None else float(frame.state.position[2])
        target = np.array([pose[0], pose[1], z])
        for client in self.studio.server.get_clients().values():
            position, look_at = camera.followed(client.camera.position, client.camera.look_at, target)
            client.camera.position, client.camera.look_at = position, look_at

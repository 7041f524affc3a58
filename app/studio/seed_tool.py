"""Click-to-seed, like RViz's "2D Pose Estimate": arm, click the position, click again for the heading;
or, without arming, shift + drag on the map from the position towards the heading (RViz's press-and-drag).

The click's ray (from viser's scene.on_click) is intersected with the ground plane z = 0; the pose goes
to `Session.post_initial_pose` with a diagonal covariance of the chosen sigmas, which records it as an
event on the timeline (so replays reproduce it). Defaults are RViz's: sigma 0.5 m, 0.5 m, pi/12 rad
(rviz_default_plugins InitialPoseTool: covariance 0.25, 0.25, 0.06853892326654787).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from app.studio import drawing, drawing3d
from app.studio.client_values import value_of
from app.studio.diagnostics_panel import relocalization_rows
from app.studio.panel import Panel
from prism_loc.errors import UserError

MAX_SCENE_COORDINATE_M = 1e6  # m; no map reaches this far, and beyond it float32 geometry breaks down
RVIZ_SIGMA_XY_M = 0.5
RVIZ_SIGMA_YAW_RAD = math.pi / 12


def finite_vector(values: Any, what: str) -> np.ndarray:
    """(3,) float from a pointer event's vector; the page sent it, so it is checked like a file's field."""
    try:
        vector = np.asarray(values, dtype=float).reshape(3)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{what}: expected 3 numbers") from exc
    if not np.all(np.isfinite(vector)) or np.max(np.abs(vector)) > MAX_SCENE_COORDINATE_M:
        raise UserError(f"{what}: expected finite coordinates within {MAX_SCENE_COORDINATE_M:g} m")
    return vector


def seed_covariance(sigma_x: float, sigma_y: float, sigma_yaw: float) -> np.ndarray:
    """(3, 3) diagonal covariance over x, y, yaw from standard deviations (m, m, rad)."""
    return np.diag([sigma_x**2, sigma_y**2, sigma_yaw**2])


class PoseClickTool:
    """Two clicks -> one pose; pure state machine, fed ground points, so tests need no browser."""

    def __init__(self) -> None:
        self.first: np.ndarray | None = None

    def feed(self, ground_xy: np.ndarray) -> np.ndarray | None:
        """Give one click's ground point; returns the pose after the second click, else None."""
        if self.first is None:
            self.first = np.asarray(ground_xy, dtype=float)
            return None
        pose = drawing.pose_from_clicks(self.first, ground_xy)
        self.first = None
        return pose


def drag_pose(start_xy: np.ndarray, end_position: np.ndarray, camera_position: np.ndarray) -> np.ndarray | None:
    """(3,) pose of a drag that started on the ground at `start_xy` and ends at `end_position`.

    viser reports the drag's end on a camera-facing plane through the grab point, so the ground point under
    the pointer is where the camera's ray through `end_position` meets z = 0.
    """
    camera = np.asarray(camera_position, dtype=float)
    end = drawing.ray_ground_point(camera, np.asarray(end_position, dtype=float) - camera)
    return None if end is None else drawing.pose_from_clicks(np.asarray(start_xy, dtype=float)[:2], end)


class InitialPosePanel(Panel):
    title = "Initial pose"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title):
            self.arm = gui.add_button(
                "Set initial pose",
                icon="map-pin",
                hint="Click the robot's position on the map, then a point it faces (or shift + drag on the map)",
            )
            self.status = gui.add_markdown("")
            self.waiting = gui.add_markdown("", visible=False)
            self.sigma_xy = gui.add_slider(
                "sigma x, y [m]", min=0.05, max=5.0, step=0.05, initial_value=RVIZ_SIGMA_XY_M
            )
            # RViz's pi/12 exactly, not rounded to the step: the default seed is RViz's covariance to the bit
            self.sigma_yaw = gui.add_slider(
                "sigma yaw [rad]", min=0.001, max=math.pi, step=0.001, initial_value=RVIZ_SIGMA_YAW_RAD
            )
        self.arm.on_click(self.callback(self._on_arm))
        self._tool = PoseClickTool()
        self._click_callback = self.callback(self._on_click)  # one object: registered and removed by identity
        self._armed = False
        self._lock = threading.Lock()
        self.last_pose: np.ndarray | None = None
        self._seed_settled = False  # a frame has shown last_pose in effect
        self._marker = None
        self._plane_grid = None
        self._drag_start: np.ndarray | None = None
        self._ground: dict | None = None  # the backend's ground field drawable (3D maps): clicks land on it

    def _on_arm(self, _event) -> None:
        with self._lock:
            if self._armed:
                self._disarm("cancelled")
                return
            self._armed = True
            self._tool = PoseClickTool()
        self.studio.server.scene.on_click()(self._click_callback)
        self.status.content = "click the robot's **position** on the map"
        self.arm.label = "Cancel"

    def _disarm(self, message: str) -> None:
        self._armed = False
        self.studio.server.scene.remove_click_callback(self._click_callback)
        self.status.content = message
        self.arm.label = "Set initial pose"

    def _on_click(self, event: Any) -> None:
        self.handle_ray(
            finite_vector(event.ray_origin, "click ray origin"), finite_vector(event.ray_direction, "click ray")
        )

    def handle_ray(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
        """One click's ray; after the second, posts the pose and returns it (for tests: no browser needed)."""
        surface = drawing3d.ray_surface_point(origin, direction, self._ground)
        point = None if surface is None else surface[:2]
        if point is None:
            self.status.content = "that click missed the ground: click on the map"
            return None
        with self._lock:
            if not self._armed:
                return None
            pose = self._tool.feed(point)
            if pose is None:
                self._mark(surface)
                self.status.content = f"position ({point[0]:.2f}, {point[1]:.2f}) m: now click where it **faces**"
                return None
            self._disarm("")
        self._unmark()
        self._post(pose)
        return pose

    def _on_drag(self, event: Any) -> None:
        if event.phase == "start":
            self._drag_start = finite_vector(event.start_position, "drag start")[:2]
            return
        if event.phase != "end" or self._drag_start is None:
            return
        end = finite_vector(event.end_position, "drag end")
        camera = finite_vector(event.client.camera.position, "camera position")
        pose = drag_pose(self._drag_start, end, camera)
        self._drag_start = None
        if pose is not None:
            self._post(pose)

    def _post(self, pose: np.ndarray) -> None:
        sigma_xy, sigma_yaw = float(value_of(self.sigma_xy)), float(value_of(self.sigma_yaw))
        self.last_pose, self._seed_settled = pose, False
        self.status.content = f"seeded at ({pose[0]:.2f}, {pose[1]:.2f}) m, {math.degrees(pose[2]):.0f}°"
        self.studio.post_initial_pose(pose, seed_covariance(sigma_xy, sigma_xy, sigma_yaw))

    def _ensure_drag_plane(self, grid: Any) -> None:
        """An invisible quad over the map that catches shift + drag (plain drags still orbit the camera)."""
        if grid is self._plane_grid or not hasattr(grid, "extent"):
            return
        self._plane_grid = grid
        width, height = grid.extent
        x0, y0, yaw = grid.origin
        corners = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
        c, s = np.cos(yaw), np.sin(yaw)
        xy = corners @ np.array([[c, s], [-s, c]]) + [x0, y0]
        plane = self.studio.server.scene.add_mesh_simple(
            "/seeds/drag_plane",
            # just above the map texture (z = -0.002) and below everything else, so that its (invisible) depth
            # never hides a layer
            np.column_stack([xy, np.full(4, -0.001)]).astype(np.float32),
            np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            opacity=0.0,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        plane.on_drag("left", modifier="shift")(self.callback(self._on_drag))

    def update(self, frame) -> None:
        self._ground = (frame.state.drawables or {}).get("ground")
        # "seeded at ..." only while that seed stands: gone after a reopen, a re-run without it, a global search.
        # Judged only once a frame has shown the seed in effect: frames captured before it arrived say nothing.
        if self.last_pose is not None:
            present = any(np.allclose(seed, self.last_pose) for seed in frame.seeds)
            if present and frame.state.relocalization is None:
                self._seed_settled = True
            if self._seed_settled and (not present or frame.state.relocalization is not None):
                self.last_pose, self._seed_settled = None, False
                self.status.content = ""
        self._ensure_drag_plane(frame.grid)
        # A log without /initialpose leaves the filter waiting: say what to do, where the button is.
        waiting = frame.grid is not None and not frame.state.initialized and frame.state.relocalization is None
        self.waiting.content = "the filter is **waiting for an initial pose**: set one on the map" if waiting else ""
        self.waiting.visible = waiting

    def _mark(self, point: np.ndarray) -> None:
        self._marker = self.studio.server.scene.add_icosphere(
            "/seeds/pending",
            radius=0.15,
            color=(150, 40, 220),
            position=(float(point[0]), float(point[1]), float(point[2] if len(point) > 2 else 0.0) + 0.05),
        )

    def _unmark(self) -> None:
        if self._marker is not None:
            self._marker.remove()
            self._marker = None


def relocalization_stage(status: str | None) -> str:
    """What a global localization's status means for the user now, the same for laser2d's and the 3D search's
    (`EstimatorState.relocalization`); "" when idle."""
    if not status:
        return ""
    if status.startswith("verifying "):
        counted, goal = status.removeprefix("verifying ").split("/")
        return f"verifying the candidates: {counted} of {goal} moving scans counted"
    return {
        "searching": "searching the whole map at the next scan",
        "pending: waiting for motion": "candidates found: move, the next scans tell them apart",
        "committed": "committed: the best candidate is the pose",
        "ambiguous": "ambiguous: no candidate dominates; set the pose, or drive on and press Localize globally again",
    }.get(status, status)


def progress_markdown(state) -> str:
    """The panel's text: the stage in words, then the status, search time, scans and candidates as reported."""
    rows = relocalization_rows(state)
    if not rows:
        return ""
    return relocalization_stage(state.relocalization) + "\n\n" + " · ".join(f"**{k}** {v}" for k, v in rows)


class GlobalLocalizationPanel(Panel):
    """One button: search the whole map for the pose (branch-and-bound + verification in the backend).

    Posted as a Session event, like an initial pose, so seeking and replays reproduce it. A backend without
    global localization answers with a UserError, shown in the banner.
    """

    title = "Global localization"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        with self.gui.add_folder(self.title, expand_by_default=False):
            self.start = self.gui.add_button(
                "Localize globally", icon="world-search", hint="Forget the pose and search the whole map for it"
            )
            self.status = self.gui.add_markdown("")
        self.start.on_click(self.callback(lambda _e: studio.start_global_localization()))

    def update(self, frame) -> None:
        content = progress_markdown(frame.state)
        if content != self.status.content:  # markdown resends on assignment
            self.status.content = content

"""The studio: wires the Session (on the replay thread), the layers and panels (drawn by the renderer).

Every GUI action goes through a method here that posts a function of the session to the replay thread
(`controller.post`), so the Session is only ever touched by that thread. Frames are captured there and
drawn by the renderer in one `server.atomic()` block. The scene and GUI are server-global, so every
connected browser sees the same state.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.studio import params_io
from app.studio.ab_session import ABCompare
from app.studio.capture import capture_frame
from app.studio.data_roots import DataRoots
from app.studio.frame import Frame
from app.studio.layer_menu import LayerMenu
from app.studio.panel import quietly
from app.studio.registry import LAYERS, PANELS
from app.studio.render import FrameRenderer
from app.studio.replay import ReplayController, step_one_scan
from app.studio.source_panel import reference_choices
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS


@dataclass(frozen=True)
class Source:
    """What to open: paths as the user typed them."""

    log_path: str
    map_path: str | None = None
    backend: str = "laser2d"
    params_path: str | None = None
    seed: int = 0
    topics: dict[str, str] = dataclasses.field(default_factory=dict)  # role -> topic the user named
    max_map_cells: int = DEFAULT_MAX_MAP_CELLS  # the largest map image read (--max-map-cells)
    # live (`--connect`): the robot's foxglove_bridge instead of a log, and what to do with it; command line only
    connect: str | None = None
    record_to: str | None = None
    publish: bool = False

    @property
    def mode(self) -> str:
        """ "live" when connecting to a robot, else "replay": which panels the studio shows."""
        return "live" if self.connect else "replay"

    def with_paths(self, **changes: Any) -> Source:
        return dataclasses.replace(self, **changes)


def open_source(source: Source, params: Any = None) -> Any:
    """The Session of `source` (a UserError naming the file or field when it cannot open); `params`: these
    parameters instead of the source's file or the defaults. Live: a LiveSession connected to `source.connect`."""
    common = dict(
        map_path=source.map_path,
        backend=source.backend,
        params=params,
        params_path=source.params_path,
        seed=source.seed,
        topics=dict(source.topics) or None,
        max_map_cells=source.max_map_cells,
    )
    if source.connect:
        from prism_loc.live.session import open_live

        return open_live(source.connect, record_to=source.record_to, publish=source.publish, **common)
    from prism_loc.replay.open_session import open_session

    return open_session(source.log_path, **common)


class Studio:
    def __init__(
        self,
        server: Any,
        source: Source,
        layers: tuple = LAYERS,
        panels: tuple = PANELS,
        data_roots: DataRoots | None = None,
    ) -> None:
        self.server = server
        self.source = source
        self.data_roots = data_roots or DataRoots.around(source)
        self.url = ""  # the link with the token, set by start_studio
        self.reference_choices: dict[str, str | None] = {}  # label -> topic the page may pick as the reference
        self.reference_in_use: str | None = None  # the session's reference topic (named, or found by type)
        self.guard: Any = None
        self.seed = int(source.seed)
        self.lock = threading.Lock()  # guards params, seed, error and the texts below
        self.params: Any = None
        self.params_type: type | None = None
        self.error = ""
        self.summary = ""
        self.tuning_status = ""
        self.view_height_m: float | None = None  # the last moved camera's (marker_size.view_height_m), under lock
        self.controller = ReplayController(self._capture, on_error=self.show_error)
        self.ab = ABCompare(self)  # A/B: B beside A (controller.companion), its actions
        self.renderer = FrameRenderer(self._draw)
        self.layers = [cls(server) for cls in layers]
        # the replay controls, data and A/B panels need a log; a live source shows the Live panel instead
        self.panels = [cls(self) for cls in panels if source.mode in getattr(cls, "modes", ("replay", "live"))]
        # last in the side panel; offers the layers the open backend draws (and the legend panel lists them)
        self.layer_menu = LayerMenu(server.gui, self.layers, self._toggle, self.show_error)

    # --- lifecycle -------------------------------------------------------------------------------------
    def start(self) -> Studio:
        self.controller.start()
        self.renderer.start()
        return self

    def close(self) -> None:
        self.controller.stop()
        self.renderer.stop()
        session = self.controller.session
        if callable(getattr(session, "close", None)):
            session.close()  # live: the connection ends and the recording gets its summary

    def open(self, source: Source, keep_params: bool = False, opened: Any = None):
        """Open a map + log on the replay thread; on a UserError the page shows it and the old session stays.

        `keep_params`: carry the parameters in effect over (same backend), instead of the source's file or defaults.
        `opened`: the Session of `source`, already opened (the command line's, checked before the server started).
        """
        with self.lock:
            kept = self.params if keep_params and source.backend == self.source.backend else None

        def action(_old: Any) -> Any:
            session = opened if opened is not None else open_source(source, None if source.params_path else kept)
            if _old is not None and _old is not session and callable(getattr(_old, "close", None)):
                _old.close()  # a live session's connection and recording end with it
            self.controller.live = hasattr(session, "live")
            self.controller.playing = self.controller.live  # live: the view follows the robot from the start
            self.controller.session, self.controller.companion = session, None  # B was on the old data set
            self.layer_menu.reset()  # the new backend's layers, not the old one's
            with self.lock:
                self.source, self.seed, self.error = source, int(source.seed), ""
                self.params, self.params_type = session.params, type(session.params)
                self.summary = self._summarize(session)
                self.reference_choices = reference_choices(session)
                self.reference_in_use = session.topics.get("reference")
            self._refresh_tuning_status()
            for panel in self.panels:
                getattr(panel, "on_open", lambda _p: None)(session.params)
            self._frame_camera(session.grid)
            self.notify("Opened", f"{Path(session.log_path).name} · {session.backend} · {session.duration:.1f} s")
            return session

        return self.controller.post(action)

    # --- actions from the panels ------------------------------------------------------------------------
    def set_reference(self, topic: str | None):
        """Compare against another reference topic (or none): the log is reopened with the parameters in effect."""
        with self.lock:
            source = self.source
        topics = {role: t for role, t in source.topics.items() if role != "reference"}
        if topic is not None:
            topics["reference"] = topic
        return self.open(source.with_paths(topics=topics), keep_params=True)

    def step_scan(self):
        return self.controller.post(
            lambda s: s and step_one_scan(s, lambda r: r.topic in (s.topics["scan"], s.topics["points"]))
        )

    def post_initial_pose(self, pose: np.ndarray, covariance: np.ndarray):
        """Seed the filter; live, also send it to the robot as /initialpose (its own localization re-seeds)."""
        where = f"({pose[0]:.2f}, {pose[1]:.2f}) m, {np.degrees(pose[2]):.0f}°"

        def action(session: Any) -> Any:
            if session is None:
                return None
            event = session.post_initial_pose(pose, covariance)
            link = getattr(session, "live", None)
            if link is not None:
                frame_id = getattr(session.params_in_effect, "global_frame_id", "map")
                sent = link.publisher.initial_pose(pose, covariance, event.stamp, frame_id)
                robot = (
                    "sent to the robot on /initialpose"
                    if sent
                    else "not sent: the robot's server offers no clientPublish"
                )
                self.notify("Initial pose", f"{where}: {robot}")
            return event

        future = self.controller.post(action)
        self.notify("Initial pose", f"{where}: the filter starts again from it")
        return future

    def start_global_localization(self):
        future = self.controller.post(lambda s: s and s.start_global_localization())
        self.notify("Global localization", "searching the whole map; the candidates appear on it")
        return future

    def set_param(self, name: str, value: Any):
        """One control changed: validated now, applied from the estimator's next update."""
        with self.lock:
            current = self.params
        if current is None:
            return None
        try:
            params = P.replace(current, source="tuning", **{name: value})
        except UserError as exc:
            self.show_error(str(exc))
            self._show_params(current)  # put the control back to the value in effect
            return None
        return self._apply(params)

    def set_all_params(self, params: Any):
        """Reset to defaults or a loaded file: every control follows, applied from the next update."""
        P.validate(params, source="params")
        self._show_params(params)
        return self._apply(params)

    def rerun_from_start(self, seed: int):
        """Restart the log with the panel's parameters as the base (earlier parameter events dropped) and `seed`."""
        with self.lock:
            self.seed, params = int(seed), self.params

        def action(session: Any) -> None:
            session.events[:] = [e for e in session.events if e.kind != "params"]
            session.restart(seed=int(seed), params=params)
            if self.controller.companion is not None:  # A/B: B from the start too, with B's parameters
                self.controller.companion.session.restart(seed=int(seed))
            self.notify("Re-running", f"from the start with these parameters, seed {int(seed)}")

        self._refresh_tuning_status()
        return self.controller.post(lambda s: s and action(s))

    def rerun_from_here(self):
        with self.lock:
            params = self.params

        def action(session: Any) -> None:
            session.rerun_from_here(params)
            self.notify("Re-running", f"from {session.time - session.start:.1f} s with these parameters")

        return self.controller.post(lambda s: s and action(s))

    def load_params_bytes(self, name: str, content: bytes):
        """An uploaded parameter file (ours or nav2's), at most `params_io.MAX_UPLOAD_BYTES`."""

        def load() -> None:
            params = params_io.load_params_bytes(self.source.backend, name, content)
            self.set_all_params(params)
            self.notify("Parameters loaded", f"{params_io.display_name(name)}: {len(P.spec(params))} parameters")

        return self._guarded(load)

    def params_yaml_bytes(self, nav2: bool = False) -> bytes:
        """The parameters in effect as ours (loads back equal) or nav2's `amcl:` YAML, for a download."""
        with self.lock:
            params = self.params
        if params is None:
            raise UserError("no data set is open: open a map and a log under Data first")
        return params_io.params_bytes(params, self.source.backend, nav2=nav2)

    def show_params_in_effect(self, params: Any) -> None:
        """The panels show `params`, already in effect in the session (A/B swap and adopt): no event is posted."""
        with self.lock:
            self.params = params
        self._show_params(params)
        self._refresh_tuning_status()

    def show_error(self, message: str) -> None:
        message = self.data_roots.redacted(message)  # paths relative to their data root, not the server's
        with self.lock:
            self.error = message
        self.notify("prism_loc", message, color="red")
        self.controller.request_frame()

    def set_view_height(self, height_m: float | None) -> None:
        """A browser's camera moved (the View panel): particles and the robot are resized from the next frame."""
        with self.lock:
            changed, self.view_height_m = height_m != self.view_height_m, height_m
        if changed:
            self.controller.request_frame()

    def clear_error(self) -> None:
        with self.lock:
            self.error = ""
        self.controller.request_frame()

    def notify(self, title: str, body: str, color: str | None = None) -> None:
        """A toast in every connected browser (viser's notifications are per client)."""
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, auto_close_seconds=8.0)

    @staticmethod
    def backend_names() -> tuple[str, ...]:
        try:
            from prism_loc.backends import BACKENDS
        except ImportError:
            return ("laser2d",)
        return tuple(BACKENDS)

    # --- internals ---------------------------------------------------------------------------------------
    def _apply(self, params: Any):
        with self.lock:
            self.params = params
        self._refresh_tuning_status()
        return self.controller.post(lambda s: s and s.set_params(params))

    def _guarded(self, fn: Any) -> Any:
        try:
            if self.params is None:
                raise UserError("no data set is open: open a map and a log under Data first")
            return fn()
        except UserError as exc:
            self.show_error(str(exc))
            return None

    def _show_params(self, params: Any) -> None:
        for panel in self.panels:
            getattr(panel, "on_params", lambda _p: None)(params)

    def _refresh_tuning_status(self) -> None:
        with self.lock:
            params, seed = self.params, self.seed
        if params is None:
            return
        changed = [i.name for i in P.spec(params) if getattr(params, i.name) != i.default]
        what = (
            "defaults"
            if not changed
            else f"{len(changed)} changed: {', '.join(changed[:6])}{' ...' if len(changed) > 6 else ''}"
        )
        self.tuning_status = f"seed {seed} · {what}"
        self.controller.request_frame()

    @staticmethod
    def _summarize(session: Any) -> str:
        topics = ", ".join(f"{role} `{topic}`" for role, topic in session.topics.items() if topic)
        world = session.grid
        if hasattr(world, "width"):
            size = f"{world.width} x {world.height} cells at {world.resolution:g} m"
        elif hasattr(world, "xyz"):
            size = f"{len(world.xyz):,} map points"
        else:
            size = ""
        return f"**{Path(session.log_path).name}** · {session.backend} · {session.duration:.1f} s · {size}\n\n{topics}"

    def _frame_camera(self, world: Any) -> None:
        """A new map: the panels that place the camera frame it (the View panel: top-down on a grid)."""
        with quietly():
            for panel in self.panels:
                getattr(panel, "on_map", lambda _w: None)(world)

    def _toggle(self, layer: Any, visible: bool) -> None:
        layer.visible = visible
        self.controller.request_frame()

    def _capture(self, session: Any, controller: ReplayController) -> None:
        """On the replay thread: copy what the frame needs and hand it to the renderer (never blocks)."""
        with self.lock:
            error, view = self.error, self.view_height_m
        frame = capture_frame(session, controller, error=error, companion=controller.companion, view_height_m=view)
        self.renderer.submit(frame)

    def _draw(self, frame: Frame) -> None:
        with self.server.atomic(), quietly():
            for layer in self.layers:
                layer.update(frame)
            self.layer_menu.update(frame)
            for panel in self.panels:
                panel.update(frame)

"""What is open: map, log, backend and parameter file as editable paths; and the error banner.

Bad input (a wrong map, a log without scans, odometry missing) raises a UserError while opening; the
message appears in the banner at the top of the panel and as a notification, the previous session (if
any) keeps running, and the user can correct a path under Data and press Open again.
"""

from __future__ import annotations

from app.studio.panel import Panel, user_callback


class ErrorBanner(Panel):
    """The last user error, above everything else, until dismissed or a data set opens."""

    title = "Error"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        self.text = self.gui.add_markdown("", visible=False)
        self.dismiss = self.gui.add_button("Dismiss", color="red", visible=False)
        self.dismiss.on_click(user_callback(lambda _e: studio.clear_error()))

    def update(self, frame) -> None:
        message = frame.error
        if message and frame.grid is None:
            message += " · correct the paths under **Data** and press Open"
        self.text.content = f"<span style='color:#c00'>**Error:** {message}</span>" if message else ""
        self.text.visible = self.dismiss.visible = bool(message)


class SourcePanel(Panel):
    title = "Data"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        source = studio.source
        with gui.add_folder(self.title, expand_by_default=False):
            self.map = gui.add_text("Map", source.map_path or "", hint="Nav2 map.yaml; empty: the log's /map topic")
            self.log = gui.add_text(
                "Log", source.log_path or "", hint="ROS 2 .mcap, rosbag2 folder, .db3 or ROS 1 .bag"
            )
            self.backend = gui.add_dropdown("Backend", studio.backend_names(), initial_value=source.backend)
            self.params = gui.add_text(
                "Params", source.params_path or "", hint="Parameter YAML (ours or nav2's); empty: defaults"
            )
            self.open = gui.add_button("Open", icon="folder-open", hint="Open this map and log (the replay restarts)")
            self.summary = gui.add_markdown("")
        self.open.on_click(user_callback(self._on_open))

    def _on_open(self, _event) -> None:
        self.studio.open(
            self.studio.source.with_paths(
                map_path=self.map.value.strip() or None,
                log_path=self.log.value.strip(),
                backend=self.backend.value,
                params_path=self.params.value.strip() or None,
            )
        )

    def update(self, frame) -> None:
        self.summary.content = self.studio.summary

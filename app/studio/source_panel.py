"""What is open: map, log, backend and parameter file as editable paths, plus the last error, readable.

Bad input (a wrong map, a log without scans, odometry missing) raises a UserError while opening; the
message appears here and as a notification, the previous session (if any) keeps running, and the user
can correct a path and press Open again.
"""

from __future__ import annotations

from app.studio.panel import Panel, user_callback


class SourcePanel(Panel):
    title = "Data"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        source = studio.source
        with gui.add_folder(self.title, expand_by_default=False):
            self.error = gui.add_markdown("")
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
        message = frame.error
        self.error.content = f"<span style='color:#c00'>**Error:** {message}</span>" if message else ""
        self.summary.content = self.studio.summary

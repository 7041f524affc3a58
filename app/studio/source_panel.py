"""What is open: map, log, backend and parameters, picked from what the server lists; and the error banner.

Bad input (a wrong map, a log without scans, odometry missing) raises a UserError while opening; the
message appears in the banner at the top of the panel and as a notification, the previous session (if
any) keeps running, and the user can pick another file under Data and press Open again. The files offered
are those under the data roots (`app/studio/data_roots.py`); the page never sends a path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.studio.panel import Panel, quietly
from prism_loc.errors import UserError

NO_REFERENCE = "(none)"


def reference_choices(session: Any) -> dict[str, str | None]:
    """label -> topic of every pose-like topic of the session's log (the page's Reference choices). Odometry
    is a common stand-in when nothing better exists, and is labelled so: it drifts, it is not ground truth."""
    from prism_loc.evaluation.reference import REFERENCE_TYPES

    choices: dict[str, str | None] = {NO_REFERENCE: None}
    for name, info in sorted(session.reader.index.topics.items()):
        if info.ros_type in REFERENCE_TYPES:
            stand_in = " (odometry: a stand-in, it drifts)" if info.ros_type.endswith("/Odometry") else ""
            choices[f"{name}{stand_in}"] = name
    return choices


class ErrorBanner(Panel):
    """The last user error, above everything else, until dismissed or a data set opens."""

    title = "Error"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        self.text = self.gui.add_markdown("", visible=False)
        self.dismiss = self.gui.add_button("Dismiss", color="red", visible=False)
        self.dismiss.on_click(self.callback(lambda _e: studio.clear_error()))

    def update(self, frame) -> None:
        message = frame.error
        if message and frame.grid is None:
            message += " · pick another map or log under **Data** and press Open"
        self.text.content = f"<span style='color:#c00'>**Error:** {message}</span>" if message else ""
        self.text.visible = self.dismiss.visible = bool(message)


NO_MAP = "(the log's /map topic)"
KEEP_PARAMS = "keep the current parameters"
DEFAULT_PARAMS = "defaults"


class SourcePanel(Panel):
    """Map and log picked from what the server found under the data roots; the page never names a path.

    A parameter file comes from the command line (`--params`) or an upload in Tuning; here the choice is to
    keep the parameters in effect, go back to defaults, or reload the command line's file.
    """

    title = "Data"
    modes = ("replay",)  # live, what is open comes from the command line only

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        roots = studio.data_roots
        source = studio.source
        self._cli_params = source.params_path
        with gui.add_folder(self.title, expand_by_default=False):
            self.map = gui.add_dropdown("Map", (NO_MAP,), hint="Nav2 map.yaml or .pcd under the data roots")
            self.log = gui.add_dropdown("Log", ("",), hint="ROS 2 .mcap, rosbag2 folder, .db3 or ROS 1 .bag")
            self.backend = gui.add_dropdown("Backend", studio.backend_names(), initial_value=source.backend)
            params = (KEEP_PARAMS, DEFAULT_PARAMS) + ((self._cli_label(),) if self._cli_params else ())
            self.params = gui.add_dropdown(
                "Params", params, hint="Upload a parameter file under Tuning; the command line's --params is listed"
            )
            self.open = gui.add_button("Open", icon="folder-open", hint="Open this map and log (the replay restarts)")
            self.reference = gui.add_dropdown(
                "Reference",
                (NO_REFERENCE,),
                hint="The pose topic errors are measured against (PoseStamped, PoseWithCovarianceStamped, Odometry)",
            )
            self.rescan = gui.add_button("Rescan folders", icon="refresh", hint="List the data roots' files again")
            self.roots = gui.add_markdown(
                "Files under: " + ", ".join(f"`{folder.name}`" for folder in roots.folders)
                + " (`--data-root` names others)"
            )  # fmt: skip
            self.summary = gui.add_markdown("")
        self._fill_choices(map_path=source.map_path, log_path=source.log_path)
        self.open.on_click(self.callback(self._on_open))
        self.reference.on_update(self.callback(self._on_reference))
        self._reference_options: tuple[str, ...] = ()
        self.rescan.on_click(self.callback(self._on_rescan))

    def _cli_label(self) -> str:
        return f"--params {Path(self._cli_params).name}"

    def _fill_choices(self, map_path: str | None, log_path: str | None) -> None:
        roots = self.studio.data_roots
        with quietly():
            self.map.options = (NO_MAP, *roots.map_labels)
            self.map.value = roots.label_of(map_path) or NO_MAP
            logs = roots.log_labels or ("",)
            self.log.options = logs
            self.log.value = roots.label_of(log_path) or logs[0]

    def _on_rescan(self, _event) -> None:
        self.studio.data_roots.rescan()
        self._fill_choices(map_path=self.studio.source.map_path, log_path=self.studio.source.log_path)

    def _on_open(self, _event) -> None:
        roots = self.studio.data_roots
        map_label, log_label, params = self.map.value, self.log.value, self.params.value
        if not log_label:
            raise UserError("Log: no log found under the data roots; start the studio with --log or --data-root")
        map_path = None if map_label == NO_MAP else str(roots.map_path(map_label))
        log_path = str(roots.log_path(log_label))
        params_path = self._cli_params if self._cli_params and params == self._cli_label() else None
        self.studio.open(
            self.studio.source.with_paths(
                map_path=map_path, log_path=log_path, backend=self.backend.value, params_path=params_path
            ),
            keep_params=params == KEEP_PARAMS,
        )

    def _on_reference(self, _event) -> None:
        choices = self.studio.reference_choices
        self.studio.set_reference(choices.get(self.reference.value))

    def update(self, frame) -> None:
        self.summary.content = self.studio.summary
        choices = self.studio.reference_choices
        options = tuple(choices) or (NO_REFERENCE,)
        current = self.studio.source.topics.get("reference") or self._reference_in_use()
        chosen = next((label for label, topic in choices.items() if topic == current), NO_REFERENCE)
        if options != self._reference_options:
            self.reference.options, self._reference_options = options, options
        if self.reference.value != chosen:
            self.reference.value = chosen

    def _reference_in_use(self) -> str | None:
        return self.studio.reference_in_use

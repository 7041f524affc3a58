"""The tuning panel, generated from the backend's parameter spec: one control per `ParamInfo`.

Like viser's URDF demo builds its joint sliders from the data-side joint limits, nothing here names a
parameter: kind picks the widget (float/int -> slider, bool -> checkbox, choice -> dropdown, str -> text),
range and step come from the spec, unit + doc + nav2 alias make the hint, and `group` makes the folders.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.studio.client_values import value_of
from app.studio.panel import Panel, quietly, user_callback
from prism_loc.params import ParamInfo, spec

# A slider with more positions than this is unusable by mouse; a number box takes its place (positions).
MAX_SLIDER_POSITIONS = 20000


def hint_for(info: ParamInfo) -> str:
    """The hover text of a control: doc, unit, range and the nav2 name users know it by."""
    parts = [f"{info.name}: {info.doc.rstrip('.')}."]  # the full identifier, as YAML files and the CLI spell it
    if info.unit:
        parts.append(f"Unit: {info.unit}.")
    if info.low is not None:
        parts.append(f"Range {info.low:g} .. {info.high:g}.")
    if info.nav2 and info.nav2 != info.name:
        parts.append(f"nav2: {info.nav2}.")
    if info.differs_from_nav2:
        parts.append(f"nav2's default: {info.nav2_default}.")
    return " ".join(parts)


def control_label(info: ParamInfo) -> str:
    """A label that wraps between words, never inside an identifier: `laser_likelihood_max_dist` [m] becomes
    "laser likelihood max dist [m]" (the exact name leads the hint)."""
    words = info.name.replace("_", " ").replace(".", " ")
    return f"{words} [{info.unit}]" if info.unit else words


def add_control(gui: Any, info: ParamInfo, value: Any) -> Any:
    """One widget for one parameter, initialised to `value`."""
    label, hint = control_label(info), hint_for(info)
    if info.kind == "bool":
        return gui.add_checkbox(label, bool(value), hint=hint)
    if info.kind == "choice":
        return gui.add_dropdown(label, info.choices, initial_value=str(value), hint=hint)
    if info.kind == "str":
        return gui.add_text(label, str(value), hint=hint)
    cast = int if info.kind == "int" else float
    low, high, step = cast(info.low), cast(info.high), cast(info.step)
    if (high - low) / step <= MAX_SLIDER_POSITIONS:
        return gui.add_slider(label, min=low, max=high, step=step, initial_value=cast(value), hint=hint)
    return gui.add_number(label, cast(value), min=low, max=high, step=step, hint=hint)


def build_param_controls(
    gui: Any, params: Any, on_change: Callable[[ParamInfo, Any], None], on_error: Callable[[str], None]
) -> dict[str, Any]:
    """Folders per group with one control per parameter; `on_change(info, handle)` fires on the user's edits."""
    controls: dict[str, Any] = {}
    groups: dict[str, list[ParamInfo]] = {}
    for info in spec(params):
        groups.setdefault(info.group, []).append(info)
    for group, infos in groups.items():
        with gui.add_folder(group.replace("_", " ").capitalize(), expand_by_default=False):
            for info in infos:
                handle = add_control(gui, info, getattr(params, info.name))
                handle.on_update(user_callback(lambda _e, info=info, handle=handle: on_change(info, handle), on_error))
                controls[info.name] = handle
    return controls


class TuningPanel(Panel):
    """Parameters by group, re-run / reset, the seed, and load / save of our YAML and nav2's `amcl:` YAML."""

    title = "Tuning"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        self._folder = gui.add_folder(self.title, expand_by_default=False)
        with self._folder:
            self.status = gui.add_markdown("")
            self.seed = gui.add_number(
                "Seed",
                int(studio.seed),
                min=0,
                max=2**31 - 1,
                step=1,
                hint="Random generator seed, used by re-run from start",
            )
            rerun_start = gui.add_button(
                "Re-run from start",
                icon="player-skip-back",
                hint="Replay from the beginning with these parameters and seed",
            )
            rerun_here = gui.add_button(
                "Re-run from here", icon="refresh", hint="Restore the filter to now and continue with these parameters"
            )
            reset = gui.add_button("Reset to defaults", icon="restore")
            with gui.add_folder("Parameter file", expand_by_default=False):
                upload = gui.add_upload_button(
                    "Load YAML",
                    icon="upload",
                    mime_type="*/*",
                    hint="A parameter file from this computer: ours (backend: + params:) or nav2's (amcl: ros__parameters:)",
                )
                download = gui.add_button(
                    "Save YAML (ours)", icon="download", hint="Download the parameters in effect; loads back equal"
                )
                download_nav2 = gui.add_button(
                    "Save nav2 amcl YAML",
                    icon="download",
                    hint="Download nav2's amcl: file (the parameters nav2 knows)",
                )
            self._controls_folder = gui.add_folder("Parameters", expand_by_default=True)
        self.controls: dict[str, Any] = {}
        self._built_for: type | None = None
        rerun_start.on_click(self.callback(lambda _e: studio.rerun_from_start(int(value_of(self.seed)))))
        rerun_here.on_click(self.callback(lambda _e: studio.rerun_from_here()))
        reset.on_click(self.callback(self._on_reset))
        upload.on_upload(self.callback(lambda e: studio.load_params_bytes(e.target.value.name, e.target.value.content)))
        download.on_click(self.callback(lambda e: self._on_download(e, nav2=False)))
        download_nav2.on_click(self.callback(lambda e: self._on_download(e, nav2=True)))

    def on_open(self, params: Any) -> None:
        """(Re)create the controls for a params type; called by the studio when a backend is loaded."""
        if type(params) is self._built_for:
            self.on_params(params)
            return
        self._controls_folder.remove()
        with self._folder:
            self._controls_folder = self.gui.add_folder("Parameters", expand_by_default=True)
            with self._controls_folder:
                self.controls = build_param_controls(self.gui, params, self._on_change, self._on_control_error)
        self._built_for = type(params)
        with quietly():
            self.seed.value = int(self.studio.seed)

    def on_params(self, params: Any) -> None:
        """Set every control to `params` without treating it as the user's edit."""
        with quietly():
            for info in spec(params):
                handle = self.controls.get(info.name)
                if handle is not None:
                    handle.value = getattr(params, info.name)

    def _on_control_error(self, message: str) -> None:
        """A value the control could not have been set to: shown, and every control back to what is in effect."""
        self.studio.show_error(message)
        self.on_params(self.studio.params)

    def _on_change(self, info: ParamInfo, handle: Any) -> None:
        self.studio.set_param(info.name, handle.value)

    def _on_reset(self, _event: Any) -> None:
        self.studio.set_all_params(self.studio.params_type())
        self.studio.notify("Parameters reset", "every parameter at its default, from the next update")

    def _on_download(self, event: Any, nav2: bool) -> None:
        content = self.studio.params_yaml_bytes(nav2=nav2)
        name = "amcl_params.yaml" if nav2 else "params.yaml"
        if event.client is not None:
            event.client.send_file_download(name, content)
            event.client.add_notification("Saved", f"{name} ({len(content)} bytes) downloaded", auto_close_seconds=6.0)

    def update(self, frame) -> None:
        self.status.content = self.studio.tuning_status

"""The tuning panel, generated from the backend's parameter spec: one control per `ParamInfo`.

Like viser's URDF demo builds its joint sliders from the data-side joint limits, nothing here names a
parameter: kind picks the widget (float/int -> slider, bool -> checkbox, choice -> dropdown, str -> text),
range and step come from the spec, unit + doc + nav2 alias make the hint, and `group` makes the folders.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.studio.panel import Panel, quietly, user_callback
from prism_loc.params import ParamInfo, spec

# A slider with more positions than this is unusable by mouse; a number box takes its place (positions).
MAX_SLIDER_POSITIONS = 20000


def hint_for(info: ParamInfo) -> str:
    """The hover text of a control: doc, unit, range and the nav2 name users know it by."""
    parts = [info.doc.rstrip(".") + "."]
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
    return f"{info.name} [{info.unit}]" if info.unit else info.name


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


def build_param_controls(gui: Any, params: Any, on_change: Callable[[ParamInfo, Any], None]) -> dict[str, Any]:
    """Folders per group with one control per parameter; `on_change(info, handle)` fires on the user's edits."""
    controls: dict[str, Any] = {}
    groups: dict[str, list[ParamInfo]] = {}
    for info in spec(params):
        groups.setdefault(info.group, []).append(info)
    for group, infos in groups.items():
        with gui.add_folder(group.replace("_", " ").capitalize(), expand_by_default=False):
            for info in infos:
                handle = add_control(gui, info, getattr(params, info.name))
                handle.on_update(user_callback(lambda _event, info=info, handle=handle: on_change(info, handle)))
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
                self.path = gui.add_text("YAML path", "params.yaml", hint="File to load from / save to (server side)")
                load = gui.add_button(
                    "Load YAML", hint="Ours (backend: + params:) or a nav2 params file (amcl: ros__parameters:)"
                )
                save = gui.add_button("Save YAML (ours)")
                save_nav2 = gui.add_button("Save nav2 amcl YAML")
                upload = gui.add_upload_button(
                    "Upload YAML", mime_type="*/*", hint="Load a parameter file from this computer"
                )
                download = gui.add_button("Download YAML", hint="Save the current parameters to this computer")
            self._controls_folder = gui.add_folder("Parameters", expand_by_default=True)
        self.controls: dict[str, Any] = {}
        self._built_for: type | None = None
        rerun_start.on_click(user_callback(lambda _e: studio.rerun_from_start(int(self.seed.value))))
        rerun_here.on_click(user_callback(lambda _e: studio.rerun_from_here()))
        reset.on_click(user_callback(lambda _e: studio.set_all_params(studio.params_type())))
        load.on_click(user_callback(lambda _e: studio.load_params_file(self.path.value)))
        save.on_click(user_callback(lambda _e: studio.save_params_file(self.path.value, nav2=False)))
        save_nav2.on_click(user_callback(lambda _e: studio.save_params_file(self.path.value, nav2=True)))
        upload.on_upload(user_callback(lambda e: studio.load_params_bytes(e.target.value.name, e.target.value.content)))
        download.on_click(user_callback(self._on_download))

    def on_open(self, params: Any) -> None:
        """(Re)create the controls for a params type; called by the studio when a backend is loaded."""
        if type(params) is self._built_for:
            self.on_params(params)
            return
        self._controls_folder.remove()
        with self._folder:
            self._controls_folder = self.gui.add_folder("Parameters", expand_by_default=True)
            with self._controls_folder:
                self.controls = build_param_controls(self.gui, params, self._on_change)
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

    def _on_change(self, info: ParamInfo, handle: Any) -> None:
        self.studio.set_param(info.name, handle.value)

    def _on_download(self, event: Any) -> None:
        content = self.studio.params_yaml_bytes()
        if event.client is not None:
            event.client.send_file_download("params.yaml", content)

    def update(self, frame) -> None:
        self.status.content = self.studio.tuning_status

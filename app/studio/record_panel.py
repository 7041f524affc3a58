"""Record: the 3D view as it plays, offered for download as a .viser file and as a standalone .html demo.

Record starts viser's scene serializer (`server.get_scene_serializer()`: the scene as it is, then every scene
message; GUI messages are not part of it). Each drawn frame inserts the wall time since the previous one, so
the recording replays at the pace the user watched. While recording, the replay's status is drawn in the scene
as labels (`StatusLabels`), since the panels are not in the file. Stop serializes once and keeps the bytes in
memory for the download buttons (`client.send_file_download`, to the browser that clicks): nothing is written
on the server, as the page never writes server files.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from app.studio.demo_page import DemoInfo, demo_html, params_rows
from app.studio.frame import Frame
from app.studio.layer_menu import legend_rows
from app.studio.panel import Panel
from app.studio.status_labels import StatusLabels
from prism_loc.errors import UserError

MAX_RECORDING_S = 600.0  # wall s: a longer recording stops by itself (its bytes are held in memory until Stop)
IDLE_TEXT = "Records the 3D view as it plays, for download as `.viser` or as a standalone `.html`."
# A recording holds what the scene does: paused, every frame is the same one (the user pressed Record, not Play).
PAUSED_TEXT = " · **paused: press Play** (Replay) to record the replay"


class RecordPanel(Panel):
    title = "Record"
    expand_by_default = False

    def __init__(self, studio) -> None:
        super().__init__(studio)
        gui = self.gui
        with gui.add_folder(self.title, expand_by_default=self.expand_by_default):
            self.status = gui.add_markdown(IDLE_TEXT)
            self.button = gui.add_button("Record", icon="player-record", hint="Start or stop recording the 3D view")
            self.download_viser = gui.add_button(
                "Download .viser", icon="download", disabled=True, hint="The recording, for viser's player"
            )
            self.download_html = gui.add_button(
                "Download .html", icon="download", disabled=True, hint="One file that plays offline in a browser"
            )
        self.button.on_click(self.callback(self._on_record))
        self.download_viser.on_click(self.callback(lambda e: self._send(e, ".viser")))
        self.download_html.on_click(self.callback(lambda e: self._send(e, ".html")))
        self._lock = threading.Lock()  # the serializer and labels: the renderer uses them, callbacks swap them
        self._serializer: Any = None
        self._labels: StatusLabels | None = None
        self._started = 0.0  # wall s
        self._last = 0.0  # wall s of the last frame recorded
        self._frames = 0
        self._legend: dict[str, tuple] = {}  # text -> row, of every layer offered while recording
        self.files: dict[str, bytes] = {}  # ".viser" / ".html" -> the last recording

    @property
    def recording(self) -> bool:
        return self._serializer is not None

    def start(self) -> None:
        with self._lock:
            if self._serializer is not None:
                return
            self._labels = StatusLabels(self.studio.server)
            self._serializer = self.studio.server.get_scene_serializer()
            self._started = self._last = time.monotonic()
            self._frames = 0
            self._legend = {}
        self.button.label, self.button.icon, self.button.color = "Stop", "player-stop", "red"
        self.status.content = "**recording** 0.0 s" + ("" if self.studio.controller.playing else PAUSED_TEXT)
        self.studio.controller.request_frame()  # the labels appear at once, paused or not

    def stop(self) -> None:
        with self._lock:
            serializer, self._serializer = self._serializer, None
            labels, self._labels = self._labels, None
            if labels is not None:
                labels.remove()
            seconds, frames = self._last - self._started, self._frames
        self.button.label, self.button.icon, self.button.color = "Record", "player-record", None
        if serializer is None:
            return
        scene = serializer.serialize()
        self.files = {".viser": scene, ".html": demo_html(scene, self._info(seconds, frames)).encode("utf-8")}
        self.download_viser.disabled = self.download_html.disabled = False
        self.status.content = (
            f"**recorded** {seconds:.1f} s, {frames} frames: `.viser` {len(scene) / 1e6:.2f} MB, "
            f"`.html` {len(self.files['.html']) / 1e6:.2f} MB"
        )

    def update(self, frame: Frame) -> None:
        """On the renderer thread, after the layers drew `frame` (inside its `server.atomic()`)."""
        stop = False
        with self._lock:
            if self._serializer is None:
                return
            assert self._labels is not None
            self._labels.update(frame)
            now = time.monotonic()
            self._serializer.insert_sleep(now - self._last)
            self._last, self._frames = now, self._frames + 1
            elapsed = now - self._started
            stop = elapsed >= MAX_RECORDING_S
            menu = getattr(self.studio, "layer_menu", None)
            for row in legend_rows(menu.offered if menu is not None else (), frame):
                self._legend.setdefault(row[1], row)
        paused = "" if frame.playing else PAUSED_TEXT
        self.status.content = f"**recording** {elapsed:.1f} s · {self._frames} frames{paused}"
        if stop:
            self.stop()

    # --- callbacks ---
    def _on_record(self, _event) -> None:
        if self.recording:
            self.stop()
        else:
            self.start()

    def _send(self, event: Any, suffix: str) -> None:
        content = self.files.get(suffix)
        if content is None:
            raise UserError("nothing recorded yet: press Record, let it play, then Stop")
        client = getattr(event, "client", None)
        if client is None:
            return
        client.send_file_download(f"{self._name()}{suffix}", content, save_immediately=True)

    # --- internals ---
    def _name(self) -> str:
        source = self.studio.source
        return f"{Path(str(source.log_path)).stem or 'recording'}-studio"

    def _info(self, seconds: float, frames: int) -> DemoInfo:
        source = self.studio.source
        log, backend = Path(str(source.log_path)).name, source.backend
        map_name = Path(str(source.map_path)).name if source.map_path else "the log’s /map"
        command = ["python", "launch.py"]
        shown = self.studio.data_roots.shown  # relative to the data root: the recording leaves the server
        if source.map_path:
            command += ["--map", shown(source.map_path)]
        command += ["--log", shown(source.log_path), "--backend", backend]
        return DemoInfo(
            title=f"prism_loc · {log} · {backend}",
            summary=(
                f"{backend} localizing on {map_name} over {log}, recorded in the studio as it played: "
                f"{seconds:.1f} s of wall time, {frames} frames, seed {self.studio.seed}."
            ),
            backend=backend,
            params=params_rows(self.studio.params),
            command=" ".join(command) + "   # the studio, then Record / Stop",
            notes=["The parameters are those in effect when the recording stopped."],
            legend=list(self._legend.values()),
        )

"""The replay's status drawn in the scene as labels, for recordings: a scene recording has no GUI panels.

One label at the map's top-right corner (log time, level and message, relocalization state, position error
against the reference when the log has one) and one beside the estimate (level, and the error when known).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio.camera import extent_of
from app.studio.frame import Frame, errors_against_reference
from app.studio.replay_panel import format_clock

LABEL_Z = 0.5  # m above the map, so the labels stay above every layer in an oblique view
ROBOT_OFFSET_M = (0.4, 0.4)  # the robot's label sits this far north-east of the estimate


def position_error(frame: Frame) -> float | None:
    """m: the last update's distance to the reference at its stamp; None without a reference (or outside it)."""
    if len(frame.reference_path) < 2 or not frame.history or len(frame.history.get("t", ())) == 0:
        return None
    error = float(errors_against_reference(frame.history, frame.reference_path)["position_error"][-1])
    return error if np.isfinite(error) else None


def status_lines(frame: Frame) -> list[str]:
    """The corner label's lines: time, level + message, relocalization, position error."""
    state = frame.state
    lines = [f"t {format_clock(frame.time - frame.start)} / {format_clock(frame.duration)}"]
    message = (state.message or "").strip()
    lines.append(f"{state.level or 'OK'}{': ' + message if message else ''}"[:120])
    if state.relocalization:
        lines.append(f"relocalization: {state.relocalization}")
    error = position_error(frame)
    if error is not None:
        lines.append(f"position error {error:.2f} m")
    return lines


class StatusLabels:
    """Owns the two label nodes under `/status`; `update(frame)` changes their text and places them."""

    key = "status"

    def __init__(self, server: Any) -> None:
        self.scene = server.scene
        self._corner: Any = None
        self._robot: Any = None
        self._world: Any = None
        self.text = ""  # the corner label's text, for tests

    def update(self, frame: Frame) -> None:
        world = frame.grid if frame.grid is not None else frame.map_cloud
        if self._corner is None or world is not self._world:
            self._world = world
            self._corner = self.scene.add_label(
                f"/{self.key}/corner", "", position=self._corner_position(frame), anchor="top-right"
            )
        self.text = "\n".join(status_lines(frame))
        if self._corner.text != self.text:
            self._corner.text = self.text
        pose = frame.state.pose
        if pose is None:
            self._drop_robot()
            return
        error = position_error(frame)
        text = f"{frame.state.level or 'OK'}" + ("" if error is None else f" · {error:.2f} m")
        position = (float(pose[0]) + ROBOT_OFFSET_M[0], float(pose[1]) + ROBOT_OFFSET_M[1], LABEL_Z)
        if self._robot is None:
            self._robot = self.scene.add_label(f"/{self.key}/robot", text, position=position, anchor="bottom-left")
            return
        self._robot.position = position
        if self._robot.text != text:
            self._robot.text = text

    def remove(self) -> None:
        for handle in (self._corner, self._robot):
            if handle is not None:
                handle.remove()
        self._corner = self._robot = self._world = None

    def _drop_robot(self) -> None:
        if self._robot is not None:
            self._robot.remove()
            self._robot = None

    @staticmethod
    def _corner_position(frame: Frame) -> tuple[float, float, float]:
        """The map's top-right (north-east) corner, clear of the player's notifications at the top left."""
        if frame.grid is not None:
            width, height = frame.grid.extent
            return float(frame.grid.origin[0] + width), float(frame.grid.origin[1] + height), LABEL_Z
        extent = extent_of(frame.grid if frame.grid is not None else _Cloud(frame.map_cloud))
        if extent is None:
            return 0.0, 0.0, LABEL_Z
        centre, size = extent
        return float(centre[0] + size[0] / 2), float(centre[1] + size[1] / 2), float(centre[2]) + LABEL_Z


class _Cloud:
    """`extent_of` takes a map object; a frame carries a point-cloud map as its bare (N, 3) points."""

    def __init__(self, xyz: Any) -> None:
        self.xyz = xyz

"""How large the particles and the robot are drawn: a share of what the view shows, so they keep their size on
screen whether the user looks at the whole map or at one corner of it.

The view's height at the camera's look-at point, 2 d tan(fov / 2) for a camera d from it (viser's cameras are
perspective), is what a browser's camera reports (`client.camera`, on every move); the studio keeps the last one
moved (the scene is shared: one size for every browser). Before any browser reports a camera (a headless capture,
the first frame) the sizes follow the map's larger side instead, as a whole-map view would show it.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from app.studio import camera

# Shares of the view's height: 20 px and 32 px of an 800 px page, arrows read as arrows and the robot stands out of
# its particles (at 2 % and 3 %, seen on the 3D sample from 6 m, the robot's axes were lost among the particles);
# on a whole-map view of the 25 m sample (27.5 m high) 0.7 m and 1.1 m.
PARTICLE_VIEW_SHARE = 0.025
ROBOT_VIEW_SHARE = 0.04
# The view's height moves in steps of 2^(1/4) (19 %): a zoom gesture resends the sizes a few times, not at every
# camera message, and a size within a step of the exact one is not seen.
VIEW_STEP = 2.0**0.25
SIZE_BOUNDS_M = (0.01, 100.0)  # a cm to a block: beyond them a camera is not looking at a robot

# Without a camera: shares of the map's larger side (0.5 m arrows and a 0.75 m robot on the 25 m sample, 1.2 m on
# the 40 m 3D sample, 6 m on a 200 m map), within these bounds (m): true to scale on a room-sized map.
PARTICLE_ARROW_FRACTION = 0.02
PARTICLE_ARROW_MIN_M, PARTICLE_ARROW_MAX_M = 0.25, 3.0
ROBOT_SIZE_M = 0.6  # axes length on a room-sized map: a TurtleBot's footprint
ROBOT_SIZE_FRACTION = 0.03
ROBOT_SIZE_MAX_M = 10.0


def view_height_m(position: Any, look_at: Any, fov: float) -> float | None:
    """The height (m) a perspective camera at `position` looking at `look_at` with vertical `fov` (rad) shows there,
    rounded to a power of VIEW_STEP; None for a camera that says nothing (not reported yet, or degenerate)."""
    distance = float(np.linalg.norm(np.asarray(position, dtype=float) - np.asarray(look_at, dtype=float)))
    height = 2.0 * distance * math.tan(0.5 * float(fov))
    if not (math.isfinite(height) and height > 0.0):
        return None
    return VIEW_STEP ** round(math.log(height, VIEW_STEP))


def particle_arrow_m(map_size_m: float | None, view_m: float | None = None) -> float:
    """A particle arrow's length: PARTICLE_VIEW_SHARE of the view's height `view_m`, else from the map's larger
    side `map_size_m` (None: no map, the smallest)."""
    if view_m is not None:
        return float(np.clip(PARTICLE_VIEW_SHARE * view_m, *SIZE_BOUNDS_M))
    if map_size_m is None:
        return PARTICLE_ARROW_MIN_M
    return float(np.clip(PARTICLE_ARROW_FRACTION * map_size_m, PARTICLE_ARROW_MIN_M, PARTICLE_ARROW_MAX_M))


def robot_size_m(map_size_m: float | None, view_m: float | None = None) -> float:
    """The estimate's drawn size: ROBOT_VIEW_SHARE of the view's height `view_m`, else readable on a whole-map view
    of a large map and true to scale on a small one."""
    if view_m is not None:
        return float(np.clip(ROBOT_VIEW_SHARE * view_m, *SIZE_BOUNDS_M))
    if map_size_m is None:
        return ROBOT_SIZE_M
    return float(np.clip(ROBOT_SIZE_FRACTION * map_size_m, ROBOT_SIZE_M, ROBOT_SIZE_MAX_M))


class MapSize:
    """The larger side (m) of the map a frame shows, grid or cloud (`camera.extent_of`), computed once per map."""

    def __init__(self) -> None:
        self._world: Any = None
        self.size_m: float | None = None

    def of(self, frame: Any) -> float | None:
        world = frame.grid if frame.grid is not None else frame.map_cloud
        if world is not self._world:
            self._world = world
            extent = None
            if world is not None:
                extent = camera.extent_of(world if frame.grid is not None else SimpleNamespace(xyz=world))
            self.size_m = None if extent is None else float(max(extent[1]))
        return self.size_m

"""Camera placements for the map, as RViz users expect them: top-down (TopDownOrtho) by default, orbit on request.

viser 1.1.1 has perspective cameras only; a narrow field of view from high above is near-orthographic (at 20 deg
the scale across a flat map varies by under 2 %), which is what RViz's TopDownOrtho gives. The camera sits a
hair south of straight above so that, with the scene's +z up, screen up is world +y (north up) and the orbit
controls keep a well-defined up direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TOP_DOWN_FOV_RAD = math.radians(20.0)
ORBIT_FOV_RAD = math.radians(75.0)  # viser's default (three.js PerspectiveCamera)
TOP_DOWN_TILT = 0.02  # southward offset / height: ~1 deg off vertical
ORBIT_SOUTH, ORBIT_HEIGHT = 0.35, 1.0  # fractions of the map size, the studio's old default view
MARGIN = 1.1  # the map's larger side fills this fraction of the view's smaller side
# the studio's control panel (viser's "large" width, ~400 of 1280 px) covers the right of the view: the map is
# fitted into, and centred in, what is left of it
PANEL_FRACTION = 0.3


@dataclass(frozen=True)
class View:
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    fov: float  # rad, vertical


def extent_of(world) -> tuple[np.ndarray, np.ndarray] | None:
    """(centre (3,), size (2,) m) of an occupancy grid or a point-cloud map; None for anything else."""
    if hasattr(world, "extent"):  # an occupancy grid
        width, height = world.extent
        return np.array([world.origin[0] + width / 2, world.origin[1] + height / 2, 0.0]), np.array([width, height])
    xyz = getattr(world, "xyz", None)
    if xyz is not None and len(xyz):
        # percentiles, not min / max: one stray far point must not shrink the map to a dot
        low, high = np.percentile(np.asarray(xyz, dtype=np.float64), [1, 99], axis=0)
        return (low + high) / 2, (high - low)[:2]
    return None


def top_down(centre: np.ndarray, size: np.ndarray, aspect: float = 1.6, panel: float = PANEL_FRACTION) -> View:
    """Looking straight down at `centre` from high enough that an area `size` (m) fits with a margin in the part of
    the view the control panel leaves free (the left `1 - panel` of it), centred there."""
    free_aspect = max(aspect * (1.0 - panel), 1e-3)
    half_height = 0.5 * MARGIN * max(float(size[1]), float(size[0]) / free_aspect, 1.0)
    height = half_height / math.tan(TOP_DOWN_FOV_RAD / 2)
    cx, cy, cz = (float(v) for v in centre)
    # the view's half-width at the map's plane is half_height * aspect; the free part's centre lies `panel` of it
    # left of the view's centre, so the camera looks that far east of the map's centre
    cx += half_height * aspect * panel
    return View((cx, cy - TOP_DOWN_TILT * height, cz + height), (cx, cy, cz), TOP_DOWN_FOV_RAD)


def orbit(centre: np.ndarray, size: np.ndarray) -> View:
    """The oblique view from the south, for 3D maps and for looking around."""
    span = max(float(size[0]), float(size[1]), 1.0)
    cx, cy, cz = (float(v) for v in centre)
    return View((cx, cy - ORBIT_SOUTH * span, cz + ORBIT_HEIGHT * span), (cx, cy, cz), ORBIT_FOV_RAD)


def followed(position: np.ndarray, look_at: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera moved with its look-at point onto `target` (3,), keeping the user's offset and zoom."""
    offset = np.asarray(position, dtype=float) - np.asarray(look_at, dtype=float)
    target = np.asarray(target, dtype=float)
    return target + offset, target

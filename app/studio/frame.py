"""One frame: everything the layers and panels draw, captured from the Session on the replay thread.

Capturing copies what it takes, so the renderer thread can draw it while the replay thread moves on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.geometry import wrap_angle
from prism_loc.maps.occupancy import OccupancyGrid

EMPTY_PATH = np.zeros((0, 4))


@dataclass
class Frame:
    """What is on screen: replay clock, estimator state and the histories, as plain arrays."""

    time: float = 0.0  # s, log stamp
    start: float = 0.0
    end: float = 0.0
    playing: bool = False
    speed: float = 1.0
    rate: float = 0.0  # log seconds per wall second, measured
    loop: bool = False
    done: bool = False
    grid: OccupancyGrid | None = None
    measurement_field: np.ndarray | None = None  # (H, W) the estimator's, aligned with `grid`
    map_cloud: np.ndarray | None = None  # (N, 3) m, a point-cloud map's points (`PcdCloud.xyz`); None: no such map
    state: EstimatorState = field(default_factory=EstimatorState)
    estimate_path: np.ndarray = field(default_factory=lambda: EMPTY_PATH)  # (K, 4): t, x, y, yaw
    odometry_path: np.ndarray = field(default_factory=lambda: EMPTY_PATH)  # (K, 4)
    reference_path: np.ndarray = field(default_factory=lambda: EMPTY_PATH)  # (K, 4)
    history: dict[str, np.ndarray] = field(default_factory=dict)  # per update: t, ess, particle_count, update_ms, ...
    seeds: list[np.ndarray] = field(default_factory=list)  # (3,) initial poses posted so far
    error: str = ""  # the last user error, shown in the page
    diagnostic: Any = None  # prism_loc.diagnostics.DiagnosticStatus at `time` (Session.diagnostics)
    diagnostic_timeline: list[tuple[float, str]] = field(default_factory=list)  # (tick s, level) so far
    params: Any = None  # the parameters the estimator runs with now (Session.params_in_effect)
    capabilities: frozenset[str] = frozenset()  # what the backend declares it can do (`BackendSpec.capabilities`)
    seeking_to: float | None = None  # s, log stamp: a seek is replaying up to it (the state shown is the old one)
    # m the view shows top to bottom at its look-at point, from the camera a browser moved last (marker_size.py);
    # None before any: particles and the robot are then sized to the map
    view_height_m: float | None = None
    live: Any = None  # prism_loc.live.status.LiveStatus of a live session (the Live panel), else None
    b: Frame | None = None  # A/B: B's frame at the same time (its `label` says what B's parameters came from)
    label: str = ""

    @property
    def duration(self) -> float:
        return max(self.end - self.start, 0.0)

    @property
    def estimate_z(self) -> np.ndarray | None:
        """(K,) m, the height of each `estimate_path` row when the history carries one (a 3D backend's), else None."""
        z = self.history.get("z")
        return z if z is not None and len(z) == len(self.estimate_path) else None


def history_from_arrays(arrays: Any) -> dict[str, np.ndarray]:
    """Per-update arrays (t, x, y, yaw, particle_count, ess, update_ms) from the Session's `update_arrays()`.

    Plus "z" (m) when the arrays carry a `position` (K, 3) column with any non-zero height: a planar backend's
    history stays planar, and its paths are drawn as before.
    """
    pose = np.asarray(arrays.pose, dtype=float).reshape(-1, 3)
    history = {
        "t": np.asarray(arrays.stamp, dtype=float),
        "x": pose[:, 0],
        "y": pose[:, 1],
        "yaw": pose[:, 2],
        "particle_count": np.asarray(arrays.particle_count, dtype=float),
        "ess": np.asarray(arrays.ess, dtype=float),
        "update_ms": np.asarray(arrays.update_ms, dtype=float),
    }
    position = getattr(arrays, "position", None)
    if position is not None:
        z = np.asarray(position, dtype=float).reshape(-1, 3)[:, 2]
        if len(z) == len(pose) and np.any(z != 0.0):
            history["z"] = z
    return history


def errors_against_reference(history: dict[str, np.ndarray], reference: np.ndarray) -> dict[str, np.ndarray]:
    """Position (m) and |yaw| (rad) error of each update against the reference interpolated at its stamp.

    Linear interpolation of x, y and of the unwrapped yaw; updates outside the reference's time span get NaN
    (no extrapolation), so the plot shows a gap rather than an invented error.
    """
    t = history["t"]
    if len(reference) < 2 or len(t) == 0:
        return {"position_error": np.full(len(t), np.nan), "yaw_error": np.full(len(t), np.nan)}
    rt = reference[:, 0]
    inside = (t >= rt[0]) & (t <= rt[-1])
    rx = np.interp(t, rt, reference[:, 1])
    ry = np.interp(t, rt, reference[:, 2])
    ryaw = np.interp(t, rt, np.unwrap(reference[:, 3]))
    position = np.where(inside, np.hypot(history["x"] - rx, history["y"] - ry), np.nan)
    yaw = np.where(inside, np.abs(wrap_angle(history["yaw"] - ryaw)), np.nan)
    return {"position_error": position, "yaw_error": yaw}


def as_path(path: Any) -> np.ndarray:
    """(K, 4) t, x, y, yaw from what the Session returns (None, empty, or (K, 4))."""
    if path is None:
        return EMPTY_PATH
    array = np.asarray(path, dtype=float)
    return array.reshape(-1, 4) if array.size else EMPTY_PATH

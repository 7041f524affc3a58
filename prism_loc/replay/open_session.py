"""One way to open a replay: (map, log, backend, parameters, seed) -> a Session, for `evaluate` and the studio.

The backend's registry entry says which map it needs (`map_kind`) and whether nav2 parameter files apply;
this reads both with the same checks and messages wherever the session is opened from.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.maps.load import load_map_of_kind
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS
from prism_loc.replay.params_files import backend_params
from prism_loc.replay.session import REORDER_WINDOW, Session


def open_session(
    log_path: str | Path,
    map_path: str | Path | None = None,
    backend: str = "laser2d",
    params: Any = None,
    params_path: str | Path | None = None,
    overrides: Iterable[str] = (),
    seed: int = 0,
    topics: dict[str, str] | None = None,
    global_localization: bool = False,
    max_map_cells: int = DEFAULT_MAX_MAP_CELLS,
    reorder_window: float = REORDER_WINDOW,
) -> Session:
    """A Session of `backend` over the log, on the map file (or, for an occupancy-grid backend, the log's /map).

    Parameters: `params` as given, else the file at `params_path` (ours or nav2's), else the defaults; then
    `overrides` (`key=value`). `global_localization`: start without a pose (the log's /initialpose ignored).
    `reorder_window` (s): how late a message may be stamped behind its log time and still be replayed (Replay).
    """
    if not str(log_path or "").strip():
        raise UserError("log: expected the path of a ROS 2 .mcap, rosbag2 folder, .db3 or ROS 1 .bag")
    params, world = session_params_and_map(
        backend, map_path, params, params_path, overrides, global_localization, max_map_cells
    )
    return Session(
        log_path,
        grid=world,
        backend=backend,
        params=params,
        seed=seed,
        topics=topics,
        use_log_initial_pose=not global_localization,
        reorder_window=reorder_window,
    )


def session_params_and_map(
    backend: str,
    map_path: str | Path | None,
    params: Any,
    params_path: str | Path | None,
    overrides: Iterable[str],
    global_localization: bool,
    max_map_cells: int,
) -> tuple[Any, Any]:
    """(parameters, map or None) of a session of `backend`, read and checked (open_session; a live session too)."""
    spec = backend_spec(backend)
    if params is None:
        params = backend_params(backend, params_path, overrides)
    elif overrides:
        params = P.with_overrides(params, list(overrides))
    if global_localization:
        if "global_localization" not in spec.capabilities:
            raise UserError(f"--global: backend {backend} has no global localization")
        params = P.replace(params, source="--global", global_localization_at_start=True)
    world = None
    if map_path:
        world = load_map_of_kind(spec.map_kind, map_path, f"backend {backend}", max_map_cells)
    elif spec.map_kind == "point_cloud" and spec.map_required:
        raise UserError(f"backend {backend} needs a point-cloud map: give it with --map map.pcd")
    return params, world

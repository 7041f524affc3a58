"""Open a map file by its suffix: a Nav2 map.yaml gives an OccupancyGrid, a .pcd a PcdCloud."""

from __future__ import annotations

from pathlib import Path

from prism_loc.errors import UserError
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.maps.pcd import PcdCloud, read_pcd

MAP_KINDS = {".yaml": load_map_yaml, ".yml": load_map_yaml, ".pcd": read_pcd}


def load_map(path: str | Path) -> OccupancyGrid | PcdCloud:
    """Read a 2D Nav2 map (.yaml / .yml) or a 3D point cloud map (.pcd)."""
    path = Path(path)
    reader = MAP_KINDS.get(path.suffix.lower())
    if reader is None:
        raise UserError(f"{path}: unknown map kind {path.suffix!r}: expected a Nav2 map .yaml / .yml or a .pcd")
    return reader(path)


def load_occupancy_grid(path: str | Path, needed_by: str) -> OccupancyGrid:
    """`load_map` for a 2D backend: a point cloud is an error naming the file and who needed the grid."""
    grid = load_map(path)
    if not isinstance(grid, OccupancyGrid):
        raise UserError(f"{path}: {needed_by} needs a 2D occupancy map (a Nav2 map.yaml), got a point cloud")
    return grid

"""Open a map file by its suffix: a Nav2 map.yaml gives an OccupancyGrid, a .pcd a PcdCloud."""

from __future__ import annotations

from pathlib import Path

from prism_loc.errors import UserError
from prism_loc.maps.nav2_yaml import DEFAULT_MAX_MAP_CELLS, load_map_yaml, map_image_path
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.maps.pcd import MAX_CLOUD_POINTS, PcdCloud, read_pcd

MAP_KINDS = (".yaml", ".yml", ".pcd")


def load_map(
    path: str | Path, max_cells: int = DEFAULT_MAX_MAP_CELLS, max_points: int = MAX_CLOUD_POINTS
) -> OccupancyGrid | PcdCloud:
    """Read a 2D Nav2 map (.yaml / .yml, at most `max_cells` cells) or a 3D point cloud map (.pcd, at most
    `max_points` points). Larger maps are refused from their headers, before any pixel or point is read."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MAP_KINDS:
        raise UserError(f"{path}: unknown map kind {path.suffix!r}: expected a Nav2 map .yaml / .yml or a .pcd")
    if suffix == ".pcd":
        return read_pcd(path, max_points=max_points)
    return load_map_yaml(path, max_cells=max_cells)


def map_files(path: str | Path) -> list[Path]:
    """The files that `load_map` opens for `path`: a .pcd itself, a map.yaml and the image it names."""
    path = Path(path)
    return [path] if path.suffix.lower() == ".pcd" else [path, map_image_path(path)]


def load_occupancy_grid(path: str | Path, needed_by: str, max_cells: int = DEFAULT_MAX_MAP_CELLS) -> OccupancyGrid:
    """`load_map` for a 2D backend: a point cloud is an error naming the file and who needed the grid."""
    # A point cloud is refused by its suffix: reading millions of points to refuse them helps nobody.
    grid = None if Path(path).suffix.lower() == ".pcd" else load_map(path, max_cells=max_cells)
    if not isinstance(grid, OccupancyGrid):
        raise UserError(f"{path}: {needed_by} needs a 2D occupancy map (a Nav2 map.yaml), got a point cloud")
    return grid


def load_point_cloud_map(path: str | Path, needed_by: str, max_points: int = MAX_CLOUD_POINTS) -> PcdCloud:
    """`load_map` for a 3D backend: a Nav2 map.yaml is an error naming the file and who needed the cloud."""
    if Path(path).suffix.lower() != ".pcd":
        raise UserError(
            f"{path}: {needed_by} needs a 3D point-cloud map (a .pcd), got {Path(path).suffix or 'no suffix'}"
        )
    return read_pcd(path, max_points=max_points)


def load_map_of_kind(
    kind: str, path: str | Path, needed_by: str, max_cells: int = DEFAULT_MAX_MAP_CELLS
) -> OccupancyGrid | PcdCloud:
    """The map a backend of map kind `kind` ("occupancy_grid" | "point_cloud") localizes against."""
    if kind == "point_cloud":
        return load_point_cloud_map(path, needed_by)
    return load_occupancy_grid(path, needed_by, max_cells)

"""Nav2 map.yaml + image, read as nav2_map_server reads it and written as map_saver writes it.

Reading follows nav2_map_server/src/map_io.cpp (`loadMapYaml`, `loadMapFromFile`) as on nav2's main branch
since its Eigen rewrite (2025); older releases compared strictly (p > occupied_thresh, p < free_thresh),
averaged R, G, B and, in trinary mode, averaged alpha in as a fourth channel. The rules:
- `image` is relative to the YAML file's folder unless it starts with "/"; `resolution`, `origin` (3 numbers:
  x, y, yaw of the lower-left pixel), `negate` (int or bool), `occupied_thresh` and `free_thresh` are
  required; `mode` is trinary (default), scale or raw. Unlike nav2, geometry no robot map can have is refused
  (`occupancy.geometry_problem`).
- The image is made grey by GraphicsMagick (Rec. 601 luma on colour images) and read as 8-bit values v
  (`map_image`).
  Then, in float32 as nav2's Eigen code: p = 1 - v/255 (or v/255 when negated);
  trinary: p >= occupied_thresh -> 100, p <= free_thresh -> 0, else -1;
  scale: the same, and in between round((p - free) / (occupied - free) * 100);
  both: a pixel with alpha < 255 -> -1; raw: v itself if 0 <= v <= 100, else -1.
- Image row 0 is the top of the map: grid row 0 (at the origin) is the last image row.
So map_saver's grey 205 (p = 50/255 = 0.196078) is free under free_thresh 0.25 and unknown under 0.196.

Writing follows `tryWriteMapToFile` in trinary mode: 0 for occupied (>= rint(100 occupied_thresh)),
254 for free (<= rint(100 free_thresh)), 205 for the rest, a P5 PGM, and a YAML with
occupied_thresh 0.65 and free_thresh 0.196 so that reading gives back 100 / 0 / -1.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc.errors import UserError
from prism_loc.maps.map_image import BLOCK_CELLS, DEFAULT_MAX_MAP_CELLS, image_blocks
from prism_loc.maps.occupancy import OccupancyGrid, geometry_problem
from prism_loc.yaml_safe import load_yaml_file, shown

# DEFAULT_MAX_MAP_CELLS is load_map_yaml's default; the app and the session import it from here.
__all__ = [
    "DEFAULT_MAX_MAP_CELLS",
    "MODES",
    "SAVED_FREE_PIXEL",
    "SAVED_FREE_THRESH",
    "SAVED_OCCUPIED_PIXEL",
    "SAVED_OCCUPIED_THRESH",
    "SAVED_UNKNOWN_PIXEL",
    "load_map_yaml",
    "map_image_path",
    "occupancy_from_pixels",
    "save_map_yaml",
    "saved_pixels",
]

MODES = ("trinary", "scale", "raw")
SAVED_FREE_PIXEL = 254  # map_saver's grey levels, trinary mode
SAVED_OCCUPIED_PIXEL = 0
SAVED_UNKNOWN_PIXEL = 205
SAVED_OCCUPIED_THRESH = 0.65  # what map_saver writes into the YAML in trinary mode
SAVED_FREE_THRESH = 0.196  # between 1/255 (pixel 254) and 50/255 (pixel 205)


# ---------------------------------------------------------------------------------------------------------
# Pixels -> occupancy (map_io.cpp loadMapFromFile)


def _round_half_away(x: np.ndarray) -> np.ndarray:
    """std::round (Eigen's round): halves away from zero, unlike numpy's half-to-even."""
    whole = np.trunc(x)
    return whole + np.where(np.abs(x - whole) >= 0.5, np.sign(x), 0)


def _occupancy_block(grey, alpha, mode: str, negate: bool, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    if mode == "raw":
        result = grey.astype(np.int8)  # values above 127 wrap here and are replaced next
        result[grey > 100] = -1
        return result
    # nav2 works in float32 here (Eigen float matrices); thresholds are converted to float32 too.
    p = grey.astype(np.float32) / np.float32(255.0)
    if not negate:
        p = np.float32(1.0) - p
    occupied_f, free_f = np.float32(occupied_thresh), np.float32(free_thresh)
    result = np.full(grey.shape, -1, dtype=np.int8)
    result[p >= occupied_f] = 100
    result[p <= free_f] = 0
    if mode == "scale":
        between = (p > free_f) & (p < occupied_f)
        scaled = (p[between] - free_f) / np.float32(occupied_thresh - free_thresh) * np.float32(100.0)
        result[between] = _round_half_away(scaled).astype(np.int8)
    if alpha is not None:
        result[alpha < 255] = -1
    return result


def occupancy_from_pixels(
    grey: np.ndarray,
    alpha: np.ndarray | None,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> np.ndarray:
    """(H, W) int8 occupancy in image order (row 0 at the top), exactly as nav2_map_server computes it."""
    result = np.empty(grey.shape, dtype=np.int8)
    rows = max(1, BLOCK_CELLS // max(grey.shape[1], 1))
    for r0 in range(0, grey.shape[0], rows):
        block_alpha = None if alpha is None else alpha[r0 : r0 + rows]
        result[r0 : r0 + rows] = _occupancy_block(
            grey[r0 : r0 + rows], block_alpha, mode, negate, occupied_thresh, free_thresh
        )
    return result


# ---------------------------------------------------------------------------------------------------------
# map.yaml


def _number(path: Path, doc: dict[str, Any], key: str) -> float:
    if key not in doc:
        raise UserError(f"{path}: missing field {key} (nav2_map_server requires it)")
    value = doc[key]
    try:
        if isinstance(value, bool):
            raise ValueError
        number = float(value)  # yaml-cpp's as<double> also converts quoted numbers
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer of 400 digits
        raise UserError(f"{path}: {key}: expected a number, got {shown(value)}") from None
    if not math.isfinite(number):
        raise UserError(f"{path}: {key}: expected a finite number, got {shown(value)}")
    return number


def _read_yaml(path: Path) -> dict[str, Any]:
    doc = load_yaml_file(path, "map YAML file")
    if not isinstance(doc, dict):
        raise UserError(f"{path}: expected a mapping with image, resolution, origin, negate and thresholds")
    return doc


def _image_path(path: Path, doc: dict[str, Any]) -> Path:
    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise UserError(f"{path}: image: expected the image file name, got {shown(image)}")
    return Path(image) if image.startswith("/") else path.parent / image


def map_image_path(path: str | Path) -> Path:
    """The image file a map.yaml names, as `load_map_yaml` would open it (absolute, or relative to the YAML's
    folder, `..` included): a caller confining reads to some folders resolves and checks it."""
    path = Path(path).expanduser()
    return _image_path(path, _read_yaml(path))


def load_map_yaml(path: str | Path, max_cells: int = DEFAULT_MAX_MAP_CELLS) -> OccupancyGrid:
    """The grid nav2_map_server would publish for this map.yaml (row 0 at the origin).

    An image of more than `max_cells` pixels is refused from its header, before it is decoded.
    """
    path = Path(path).expanduser()
    doc = _read_yaml(path)
    image_path = _image_path(path, doc)
    resolution = _number(path, doc, "resolution")
    origin = doc.get("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise UserError(f"{path}: origin: expected 3 numbers [x, y, yaw], got {shown(origin)}")
    origin_values = [_number(path, {"origin": v}, "origin") for v in origin]
    problem = geometry_problem(resolution, origin_values)
    if problem:
        raise UserError(f"{path}: {problem}")
    occupied_thresh = _number(path, doc, "occupied_thresh")
    free_thresh = _number(path, doc, "free_thresh")
    for key, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not 0.0 <= value <= 1.0:
            raise UserError(f"{path}: {key}: expected a value in [0, 1], got {value}")
    if free_thresh >= occupied_thresh:
        raise UserError(f"{path}: free_thresh {free_thresh} must be below occupied_thresh {occupied_thresh}")
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise UserError(f"{path}: mode: expected one of {', '.join(MODES)}, got {shown(mode)}")
    if "negate" not in doc:
        raise UserError(f"{path}: missing field negate (nav2_map_server requires it: 0 or 1)")
    negate = doc["negate"]
    if not isinstance(negate, int):  # bool is an int too
        raise UserError(f"{path}: negate: expected 0, 1, true or false, got {shown(negate)}")
    width, height, blocks = image_blocks(image_path, max_cells)
    problem = geometry_problem(resolution, origin_values, width, height)
    if problem:
        raise UserError(f"{path}: {problem}")
    # Filled a block at a time, flipped as it goes: grid row 0 (at the origin) is the last image row.
    data = np.empty((height, width), dtype=np.int8)
    for r0, grey, alpha in blocks:
        cells = _occupancy_block(grey, alpha, mode.lower(), bool(negate), occupied_thresh, free_thresh)
        data[height - r0 - len(cells) : height - r0] = cells[::-1]
    return OccupancyGrid(data=data, resolution=resolution, origin=np.array(origin_values))


def saved_pixels(grid: OccupancyGrid, free_thresh: float = 0.25, occupied_thresh: float = 0.65) -> np.ndarray:
    """(H, W) uint8 image (row 0 at the top) that map_saver writes for `grid` in trinary mode."""
    free_int, occupied_int = int(np.rint(free_thresh * 100.0)), int(np.rint(occupied_thresh * 100.0))
    cells = grid.data[::-1].astype(np.int16)
    pixels = np.full(cells.shape, SAVED_UNKNOWN_PIXEL, dtype=np.uint8)
    known = (cells >= 0) & (cells <= 100)
    pixels[known & (cells <= free_int)] = SAVED_FREE_PIXEL
    pixels[known & (cells > free_int) & (cells >= occupied_int)] = SAVED_OCCUPIED_PIXEL
    return pixels


def save_map_yaml(
    grid: OccupancyGrid,
    yaml_path: str | Path,
    image_name: str | None = None,
    *,
    free_thresh: float = 0.25,
    occupied_thresh: float = 0.65,
) -> Path:
    """Write `yaml_path` and a P5 PGM beside it as map_saver does in trinary mode; returns the YAML path.

    `free_thresh` / `occupied_thresh` are map_saver's save thresholds (cells <= 25 free, >= 65 occupied by
    default). Unlike map_saver, resolution and origin are written with full precision (map_saver rounds them
    to 3 decimals), so that reading gives back exactly the grid's geometry.
    """
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise UserError(f"save thresholds: expected 0 <= free {free_thresh} < occupied {occupied_thresh} <= 1")
    yaml_path = Path(yaml_path)
    image_name = image_name or yaml_path.with_suffix(".pgm").name
    pixels = saved_pixels(grid, free_thresh, occupied_thresh)
    header = f"P5\n{grid.width} {grid.height}\n255\n".encode("ascii")
    (yaml_path.parent / image_name).write_bytes(header + pixels.tobytes())
    x, y, yaw = (float(v) for v in grid.origin)
    yaml_path.write_text(
        f"image: {image_name}\n"
        "mode: trinary\n"
        f"resolution: {float(grid.resolution)!r}\n"
        f"origin: [{x!r}, {y!r}, {yaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {SAVED_OCCUPIED_THRESH}\n"
        f"free_thresh: {SAVED_FREE_THRESH}\n"
    )
    return yaml_path

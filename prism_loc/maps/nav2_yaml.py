"""Nav2 map.yaml + image, read as nav2_map_server reads it and written as map_saver writes it.

Reading follows nav2_map_server/src/map_io.cpp (`loadMapYaml`, `loadMapFromFile`) as on nav2's main branch
since its Eigen rewrite (2025); older releases compared strictly (p > occupied_thresh, p < free_thresh),
averaged R, G, B and, in trinary mode, averaged alpha in as a fourth channel. The rules:
- `image` is relative to the YAML file's folder unless it starts with "/"; `resolution`, `origin` (3 numbers:
  x, y, yaw of the lower-left pixel), `negate` (int or bool), `occupied_thresh` and `free_thresh` are
  required; `mode` is trinary (default), scale or raw.
- The image is made grey by GraphicsMagick (Rec. 601 luma on colour images) and read as 8-bit values v.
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
import yaml
from PIL import Image, UnidentifiedImageError

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid

MODES = ("trinary", "scale", "raw")
SAVED_FREE_PIXEL = 254  # map_saver's grey levels, trinary mode
SAVED_OCCUPIED_PIXEL = 0
SAVED_UNKNOWN_PIXEL = 205
SAVED_OCCUPIED_THRESH = 0.65  # what map_saver writes into the YAML in trinary mode
SAVED_FREE_THRESH = 0.196  # between 1/255 (pixel 254) and 50/255 (pixel 205)


# ---------------------------------------------------------------------------------------------------------
# Images


def _read_netpbm_grey(path: Path, blob: bytes) -> np.ndarray:
    """(H, W) uint8 of a P2 (plain) or P5 (raw) PGM, scaled to 0..255 when maxval is not 255."""
    tokens: list[bytes] = []
    pos = 2
    while len(tokens) < 3:  # width, height, maxval; '#' starts a comment up to the end of the line
        while pos < len(blob) and blob[pos : pos + 1].isspace():
            pos += 1
        if blob[pos : pos + 1] == b"#":
            pos = blob.find(b"\n", pos)
            pos = len(blob) if pos < 0 else pos
            continue
        start = pos
        while pos < len(blob) and not blob[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise UserError(f"{path}: image: PGM header ends early")
        tokens.append(blob[start:pos])
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise UserError(f"{path}: image: PGM header {b' '.join(tokens)!r} is not width height maxval") from None
    if not (0 < maxval < 65536) or width <= 0 or height <= 0:
        raise UserError(f"{path}: image: PGM header gives {width} x {height}, maxval {maxval}")
    count = width * height
    if blob[:2] == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        body = blob[pos + 1 :]  # exactly one whitespace byte separates maxval from the pixels
        if len(body) < count * dtype.itemsize:
            raise UserError(f"{path}: image: PGM truncated: {len(body)} bytes for {width} x {height} pixels")
        values = np.frombuffer(body, dtype=dtype, count=count).astype(np.int64)
    else:
        words = blob[pos:].split()
        if len(words) < count:
            raise UserError(f"{path}: image: PGM truncated: {len(words)} values for {width} x {height} pixels")
        try:
            values = np.array(words[:count]).astype(np.int64)
        except ValueError:
            raise UserError(f"{path}: image: plain PGM holds a value that is not an integer") from None
    if maxval != 255:
        values = np.rint(values * (255.0 / maxval)).astype(np.int64)
    return np.clip(values, 0, 255).astype(np.uint8).reshape(height, width)


def _luma(rgb: np.ndarray) -> np.ndarray:
    """GraphicsMagick Q16's grey of 8-bit RGB: (306 R + 601 G + 117 B) >> 10 on 16-bit values, back to 8 bits.

    PixelIntensityRec601 in GraphicsMagick's magick/colorspace.h; ScaleQuantumToChar is q / 257.
    """
    wide = rgb.astype(np.int64) * 257
    grey16 = (306 * wide[..., 0] + 601 * wide[..., 1] + 117 * wide[..., 2]) >> 10
    return (grey16 // 257).astype(np.uint8)


def read_map_image(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(grey (H, W) uint8, alpha (H, W) uint8 or None) of a map image, image row 0 at the top."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: image: file not found")
    blob = path.read_bytes()
    if blob[:2] in (b"P2", b"P5"):
        return _read_netpbm_grey(path, blob), None
    try:
        with Image.open(path) as img:
            img.load()
            if img.mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                return (np.clip(np.asarray(img, dtype=np.int64), 0, 65535) // 257).astype(np.uint8), None
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                img = img.convert("RGBA" if "A" in img.mode else "RGB")
            pixels = np.asarray(img)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise UserError(f"{path}: image: cannot be read as PGM or by Pillow ({exc})") from None
    if img.mode == "L":
        return pixels, None
    if img.mode == "LA":
        return pixels[..., 0], pixels[..., 1]
    grey = _luma(pixels[..., :3])
    return grey, (pixels[..., 3] if img.mode == "RGBA" else None)


# ---------------------------------------------------------------------------------------------------------
# Pixels -> occupancy (map_io.cpp loadMapFromFile)


def _round_half_away(x: np.ndarray) -> np.ndarray:
    """std::round (Eigen's round): halves away from zero, unlike numpy's half-to-even."""
    whole = np.trunc(x)
    return whole + np.where(np.abs(x - whole) >= 0.5, np.sign(x), 0)


def occupancy_from_pixels(
    grey: np.ndarray,
    alpha: np.ndarray | None,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> np.ndarray:
    """(H, W) int8 occupancy in image order (row 0 at the top), exactly as nav2_map_server computes it."""
    if mode == "raw":
        values = grey.astype(np.int16)
        return np.where(values <= 100, values, -1).astype(np.int8)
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
        scaled = (p - free_f) / np.float32(occupied_thresh - free_thresh) * np.float32(100.0)
        result[between] = _round_half_away(scaled[between]).astype(np.int8)
    if alpha is not None:
        result[alpha < 255] = -1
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
    except (TypeError, ValueError):
        raise UserError(f"{path}: {key}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise UserError(f"{path}: {key}: expected a finite number, got {value!r}")
    return number


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise UserError(f"{path}: map YAML file not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: expected a mapping with image, resolution, origin, negate and thresholds")
    return doc


def load_map_yaml(path: str | Path) -> OccupancyGrid:
    """The grid nav2_map_server would publish for this map.yaml (row 0 at the origin)."""
    path = Path(path).expanduser()
    doc = _read_yaml(path)
    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise UserError(f"{path}: image: expected the image file name, got {image!r}")
    image_path = Path(image) if image.startswith("/") else path.parent / image
    resolution = _number(path, doc, "resolution")
    if resolution <= 0:
        raise UserError(f"{path}: resolution: expected a positive cell size in m, got {resolution}")
    origin = doc.get("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise UserError(f"{path}: origin: expected 3 numbers [x, y, yaw], got {origin!r}")
    origin_values = [_number(path, {"origin": v}, "origin") for v in origin]
    occupied_thresh = _number(path, doc, "occupied_thresh")
    free_thresh = _number(path, doc, "free_thresh")
    for key, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not 0.0 <= value <= 1.0:
            raise UserError(f"{path}: {key}: expected a value in [0, 1], got {value}")
    if free_thresh >= occupied_thresh:
        raise UserError(f"{path}: free_thresh {free_thresh} must be below occupied_thresh {occupied_thresh}")
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise UserError(f"{path}: mode: expected one of {', '.join(MODES)}, got {mode!r}")
    if "negate" not in doc:
        raise UserError(f"{path}: missing field negate (nav2_map_server requires it: 0 or 1)")
    negate = doc["negate"]
    if not isinstance(negate, int):  # bool is an int too
        raise UserError(f"{path}: negate: expected 0, 1, true or false, got {negate!r}")
    grey, alpha = read_map_image(image_path)
    cells = occupancy_from_pixels(grey, alpha, mode.lower(), bool(negate), occupied_thresh, free_thresh)
    return OccupancyGrid(data=cells[::-1].copy(), resolution=resolution, origin=np.array(origin_values))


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

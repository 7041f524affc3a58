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
import re
import struct
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.yaml_safe import load_yaml_file, read_at_most, regular_file, shown

MODES = ("trinary", "scale", "raw")
SAVED_FREE_PIXEL = 254  # map_saver's grey levels, trinary mode
SAVED_OCCUPIED_PIXEL = 0
SAVED_UNKNOWN_PIXEL = 205
SAVED_OCCUPIED_THRESH = 0.65  # what map_saver writes into the YAML in trinary mode
SAVED_FREE_THRESH = 0.196  # between 1/255 (pixel 254) and 50/255 (pixel 205)


# ---------------------------------------------------------------------------------------------------------
# Images, read in blocks of rows: a map costs its grid (1 byte a cell) plus, for PGM, the file's bytes, plus
# blocks of _BLOCK_CELLS; no full-image int64 / float copies. Pillow's own decoded image (1 byte a cell
# for grey, 4 for RGB / RGBA / palette) lives outside numpy while the grid is filled.

DEFAULT_MAX_MAP_CELLS = 100_000_000  # 10 km x 10 km at 1 m, 500 m x 500 m at 5 cm: about 200 MB to read
_BLOCK_CELLS = 1 << 18  # cells converted at a time (a few MB of float32 temporaries)
_HEAD_BYTES = 1 << 16  # a PGM header (with its comments) must fit in this; PNG's size is in its first 24
_PLAIN_CHUNK = 1 << 20  # bytes of a plain (P2) PGM split into words at a time
_PLAIN_BYTES_PER_VALUE = 64  # a P2 file larger than this per pixel is refused before it is read
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PGM_SPACE = re.compile(rb"(?:\s|#[^\n]*)*")  # whitespace and '#' comments up to the end of their line
_PGM_WORD = re.compile(rb"\S{1,20}")
_WHITESPACE = re.compile(rb"\s")
# What Pillow raises on broken files, besides OSError: plugins raise SyntaxError, struct.error, ValueError...
_PIL_ERRORS = (OSError, ValueError, SyntaxError, EOFError, struct.error, IndexError, TypeError, ZeroDivisionError)

RowBlocks = Iterator[tuple[int, np.ndarray, "np.ndarray | None"]]  # (first row, grey (b, W) uint8, alpha or None)


def _check_cells(path: Path, width: int, height: int, max_cells: int) -> None:
    if width * height > max_cells:
        raise UserError(
            f"{path}: image: {width} x {height} pixels = {width * height} cells, more than the map limit of "
            f"{max_cells} cells (raise it with max_cells / --max-map-cells; reading takes about 2 bytes a cell)"
        )


def _pgm_header(path: Path, head: bytes) -> tuple[int, int, int, int]:
    """(width, height, maxval, offset just after maxval) of a P2 / P5 header."""
    tokens: list[bytes] = []
    pos = 2
    while len(tokens) < 3:  # width, height, maxval; '#' starts a comment up to the end of the line
        pos = _PGM_SPACE.match(head, pos).end()
        word = _PGM_WORD.match(head, pos)
        if word is None:
            if pos >= len(head) == _HEAD_BYTES:
                raise UserError(f"{path}: image: PGM header longer than {_HEAD_BYTES} bytes")
            raise UserError(f"{path}: image: PGM header ends early")
        pos = word.end()
        if pos < len(head) and not head[pos : pos + 1].isspace():
            raise UserError(f"{path}: image: PGM header word {head[word.start() : pos + 1]!r}... is too long")
        tokens.append(word.group())
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise UserError(f"{path}: image: PGM header {b' '.join(tokens)!r} is not width height maxval") from None
    if not (0 < maxval < 65536) or width <= 0 or height <= 0:
        raise UserError(f"{path}: image: PGM header gives {width} x {height}, maxval {maxval}")
    return width, height, maxval, pos


def _maxval_table(maxval: int) -> np.ndarray:
    """(maxval + 1,) uint8: a stored value v (clipped to maxval) -> rint(v * 255 / maxval), as before in int64."""
    return np.clip(np.rint(np.arange(maxval + 1) * (255.0 / maxval)), 0, 255).astype(np.uint8)


def _pgm_blocks(path: Path, head: bytes, stream, max_cells: int) -> tuple[int, int, RowBlocks]:
    width, height, maxval, pos = _pgm_header(path, head)
    _check_cells(path, width, height, max_cells)
    count = width * height
    table = _maxval_table(maxval)
    rows = max(1, _BLOCK_CELLS // width)
    if head[:2] == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        stream.seek(pos + 1)  # exactly one whitespace byte separates maxval from the pixels
        body = read_at_most(stream, count * dtype.itemsize)
        if len(body) < count * dtype.itemsize:
            raise UserError(f"{path}: image: PGM truncated: {len(body)} bytes for {width} x {height} pixels")
        values = np.frombuffer(body, dtype=dtype, count=count).reshape(height, width)

        def raw_blocks() -> RowBlocks:
            for r0 in range(0, height, rows):
                block = values[r0 : r0 + rows]
                yield r0, (block if maxval == 255 else table[np.minimum(block, maxval)]), None

        return width, height, raw_blocks()
    stream.seek(pos)
    text = read_at_most(stream, count * _PLAIN_BYTES_PER_VALUE + 1)
    if len(text) > count * _PLAIN_BYTES_PER_VALUE:
        raise UserError(
            f"{path}: image: plain PGM has more than {_PLAIN_BYTES_PER_VALUE} bytes a pixel for {width} x {height}"
        )
    return width, height, _plain_blocks(path, text, width, height, maxval, table, rows)


def _plain_blocks(path: Path, text: bytes, width: int, height: int, maxval: int, table, rows: int) -> RowBlocks:
    """Rows of a plain PGM, its words split a chunk at a time (a word list of the whole file is 40 B a word)."""
    count, got, pos, row = width * height, 0, 0, 0
    pending = np.empty(0, np.uint8)
    while row < height:
        if pos >= len(text):
            raise UserError(f"{path}: image: PGM truncated: {got} values for {width} x {height} pixels")
        space = _WHITESPACE.search(text, min(pos + _PLAIN_CHUNK, len(text)))
        end = space.start() if space else len(text)
        words = text[pos:end].split()[: count - got]
        pos = end
        try:
            values = np.array(words).astype(np.int64) if words else np.empty(0, np.int64)
        except (ValueError, OverflowError):
            raise UserError(f"{path}: image: plain PGM holds a value that is not an integer") from None
        got += len(words)
        pending = np.concatenate([pending, table[np.clip(values, 0, maxval)]])
        while len(pending) >= rows * width or (got == count and len(pending)):
            take = min(rows, height - row) * width
            yield row, pending[:take].reshape(-1, width), None
            row += take // width
            pending = pending[take:]


def _luma(rgb: np.ndarray) -> np.ndarray:
    """GraphicsMagick Q16's grey of 8-bit RGB: (306 R + 601 G + 117 B) >> 10 on 16-bit values, back to 8 bits.

    PixelIntensityRec601 in GraphicsMagick's magick/colorspace.h; ScaleQuantumToChar is q / 257.
    The largest sum, 1024 * 65535, fits in int32.
    """
    wide = rgb.astype(np.int32) * 257
    grey16 = (306 * wide[..., 0] + 601 * wide[..., 1] + 117 * wide[..., 2]) >> 10
    return (grey16 // 257).astype(np.uint8)


def _pil_pixels(img: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    """(grey, alpha or None) of an image (or a block of rows) in mode L, LA, RGB, RGBA or a 16/32-bit grey."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        return (np.clip(np.asarray(img).astype(np.int64), 0, 65535) // 257).astype(np.uint8), None
    pixels = np.asarray(img)
    if img.mode == "L":
        return pixels, None
    if img.mode == "LA":
        return pixels[..., 0], pixels[..., 1]
    return _luma(pixels[..., :3]), (pixels[..., 3] if img.mode == "RGBA" else None)


def _pil_blocks(path: Path, head: bytes, max_cells: int) -> tuple[int, int, RowBlocks]:
    if len(head) >= 24 and head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":  # checked before Pillow sees the file
        _check_cells(path, *struct.unpack(">II", head[16:24]), max_cells)
    try:
        with warnings.catch_warnings():  # our limit decides, not Pillow's warning at 89 M pixels
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(path)
    except Image.DecompressionBombError as exc:
        raise UserError(f"{path}: image: Pillow refuses it ({exc}); the map limit is {max_cells} cells") from None
    except _PIL_ERRORS as exc:
        raise UserError(f"{path}: image: cannot be read as PGM or by Pillow ({exc})") from None
    width, height = img.size
    try:
        _check_cells(path, width, height, max_cells)
    except UserError:
        img.close()
        raise

    def blocks() -> RowBlocks:
        nonlocal img
        try:
            with img:
                img.load()
                if img.mode == "P":
                    img = img.convert("RGBA" if "transparency" in img.info else "RGB")
                elif img.mode not in ("L", "LA", "RGB", "RGBA", "I;16", "I;16B", "I;16L", "I"):
                    img = img.convert("RGBA" if "A" in img.mode else "RGB")
                rows = max(1, _BLOCK_CELLS // max(width, 1))
                for r0 in range(0, height, rows):
                    yield (r0, *_pil_pixels(img.crop((0, r0, width, min(height, r0 + rows)))))
        except (*_PIL_ERRORS, Image.DecompressionBombError) as exc:
            raise UserError(f"{path}: image: cannot be read as PGM or by Pillow ({exc})") from None

    return width, height, blocks()


def _image_blocks(path: Path, max_cells: int) -> tuple[int, int, RowBlocks]:
    """(width, height, row blocks) of a map image; its size is checked against `max_cells` before decoding."""
    regular_file(path, "image", missing="image: file not found")
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise UserError(f"{path}: image: cannot be opened ({exc.strerror or exc})") from None
    with stream:
        head = stream.read(_HEAD_BYTES)
        if head[:2] in (b"P2", b"P5"):
            return _pgm_blocks(path, head, stream, max_cells)
    return _pil_blocks(path, head, max_cells)


def read_map_image(path: str | Path, max_cells: int = DEFAULT_MAX_MAP_CELLS) -> tuple[np.ndarray, np.ndarray | None]:
    """(grey (H, W) uint8, alpha (H, W) uint8 or None) of a map image, image row 0 at the top."""
    width, height, blocks = _image_blocks(Path(path), max_cells)
    grey, alpha = np.empty((height, width), np.uint8), None
    for r0, grey_block, alpha_block in blocks:
        grey[r0 : r0 + len(grey_block)] = grey_block
        if alpha_block is not None:
            alpha = np.empty((height, width), np.uint8) if alpha is None else alpha
            alpha[r0 : r0 + len(alpha_block)] = alpha_block
    return grey, alpha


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
    rows = max(1, _BLOCK_CELLS // max(grey.shape[1], 1))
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


def load_map_yaml(path: str | Path, max_cells: int = DEFAULT_MAX_MAP_CELLS) -> OccupancyGrid:
    """The grid nav2_map_server would publish for this map.yaml (row 0 at the origin).

    An image of more than `max_cells` pixels is refused from its header, before it is decoded.
    """
    path = Path(path).expanduser()
    doc = _read_yaml(path)
    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise UserError(f"{path}: image: expected the image file name, got {shown(image)}")
    image_path = Path(image) if image.startswith("/") else path.parent / image
    resolution = _number(path, doc, "resolution")
    if resolution <= 0:
        raise UserError(f"{path}: resolution: expected a positive cell size in m, got {resolution}")
    origin = doc.get("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise UserError(f"{path}: origin: expected 3 numbers [x, y, yaw], got {shown(origin)}")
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
        raise UserError(f"{path}: mode: expected one of {', '.join(MODES)}, got {shown(mode)}")
    if "negate" not in doc:
        raise UserError(f"{path}: missing field negate (nav2_map_server requires it: 0 or 1)")
    negate = doc["negate"]
    if not isinstance(negate, int):  # bool is an int too
        raise UserError(f"{path}: negate: expected 0, 1, true or false, got {shown(negate)}")
    width, height, blocks = _image_blocks(image_path, max_cells)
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

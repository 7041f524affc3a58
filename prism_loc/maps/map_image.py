"""Map images (PGM P2 / P5, and PNG or anything else Pillow reads) -> 8-bit grey and alpha, in blocks of rows.

Grey as nav2_map_server gets it from GraphicsMagick: Rec. 601 luma on colour images, 16-bit grey scaled to
8 bits, a PGM's maxval scaled to 255. The image's size is checked against a cell limit before it is decoded.
A map costs its grid (1 byte a cell) plus, for PGM, the file's bytes, plus blocks of BLOCK_CELLS; no
full-image int64 / float copies. Pillow's own decoded image (1 byte a cell for grey, 4 for RGB / RGBA /
palette) lives outside numpy while the grid is filled.
"""

from __future__ import annotations

import re
import struct
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from prism_loc.errors import UserError
from prism_loc.yaml_safe import read_at_most, regular_file

DEFAULT_MAX_MAP_CELLS = 100_000_000  # 10 km x 10 km at 1 m, 500 m x 500 m at 5 cm: about 200 MB to read
BLOCK_CELLS = 1 << 18  # cells converted at a time (a few MB of float32 temporaries)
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
    rows = max(1, BLOCK_CELLS // width)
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
                rows = max(1, BLOCK_CELLS // max(width, 1))
                for r0 in range(0, height, rows):
                    yield (r0, *_pil_pixels(img.crop((0, r0, width, min(height, r0 + rows)))))
        except (*_PIL_ERRORS, Image.DecompressionBombError) as exc:
            raise UserError(f"{path}: image: cannot be read as PGM or by Pillow ({exc})") from None

    return width, height, blocks()


def image_blocks(path: Path, max_cells: int) -> tuple[int, int, RowBlocks]:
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
    width, height, blocks = image_blocks(Path(path), max_cells)
    grey, alpha = np.empty((height, width), np.uint8), None
    for r0, grey_block, alpha_block in blocks:
        grey[r0 : r0 + len(grey_block)] = grey_block
        if alpha_block is not None:
            alpha = np.empty((height, width), np.uint8) if alpha is None else alpha
            alpha[r0 : r0 + len(alpha_block)] = alpha_block
    return grey, alpha

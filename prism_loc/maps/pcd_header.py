"""The PCD header (PCD v0.7, Rusu, "The PCD (Point Cloud Data) file format", pointclouds.org), read and checked.

FIELDS, SIZE, TYPE, COUNT per field, WIDTH x HEIGHT points, VIEWPOINT, then `DATA ascii | binary |
binary_compressed`. Every size the header gives is checked against the limits before any point is allocated:
a 175-byte file cannot make the reader allocate the 4 GB it claims.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from prism_loc.errors import UserError
from prism_loc.yaml_safe import shown

DATA_KINDS = ("ascii", "binary", "binary_compressed")
MAX_CLOUD_POINTS = 50_000_000  # about 2 GB to read as x y z float32 (see read_pcd); `max_points` raises it
MAX_POINT_BYTES = 1 << 16  # one point's record; PCL's SHOT1344 descriptor is 5376 bytes
_HEAD_BYTES = 1 << 20  # the header (up to DATA) must fit in this
_TYPE_CODES = {"F": "f", "I": "i", "U": "u"}  # PCD TYPE letter -> numpy kind
_FLOAT_SIZES = ("2", "4", "8")  # numpy has no 1-byte float; PCL writes 4 and 8
_INT_SIZES = ("1", "2", "4", "8")

Field = tuple[str, np.dtype, int]  # name, little-endian dtype, COUNT


@dataclass(frozen=True)
class PcdHeader:
    words: dict[str, list[str]]  # header key (upper case) -> its words
    data_format: str  # "ascii", "binary" or "binary_compressed"
    fields: list[Field]  # in file order, padding "_" included
    points: int  # WIDTH x HEIGHT
    viewpoint: np.ndarray  # (7,) tx ty tz qw qx qy qz


def read_header(path: Path, stream: BinaryIO, max_points: int) -> PcdHeader:
    """Read and check the header; leaves `stream` at the first data byte. UserError naming `path` otherwise."""
    words, offset = _parse_header(path, stream.read(_HEAD_BYTES))
    kind = (words["DATA"] or [""])[0].lower()
    if kind not in DATA_KINDS:
        raise UserError(f"{path}: DATA {shown(kind)}: expected one of {', '.join(DATA_KINDS)}")
    fields = _field_dtypes(path, words)
    if record_dtype(fields).itemsize > MAX_POINT_BYTES:
        raise UserError(f"{path}: SIZE x COUNT: a point of more than {MAX_POINT_BYTES} bytes")
    points = _point_count(path, words, max_points)
    viewpoint = _viewpoint(path, words)
    stream.seek(offset)
    return PcdHeader(words=words, data_format=kind, fields=fields, points=points, viewpoint=viewpoint)


def word(text: str) -> str:
    """A header word as written when short and printable, else its cut repr: messages stay one line."""
    return text if len(text) <= 40 and text.isprintable() else shown(text)


def _parse_header(path: Path, blob: bytes) -> tuple[dict[str, list[str]], int]:
    """Header keys -> their words, and the offset of the first data byte."""
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        newline = blob.find(b"\n", offset)
        if newline < 0:
            if len(blob) >= _HEAD_BYTES:
                raise UserError(f"{path}: PCD header has no DATA line in its first {_HEAD_BYTES} bytes")
            raise UserError(f"{path}: PCD header has no DATA line")
        line = blob[offset:newline].decode("ascii", errors="replace").strip()
        offset = newline + 1
        if not line or line.startswith("#"):
            continue
        key, *words = line.split()
        header[key.upper()] = words
        if key.upper() == "DATA":
            return header, offset


def _field_dtypes(path: Path, header: dict[str, list[str]]) -> list[Field]:
    names = header.get("FIELDS") or header.get("COLUMNS")  # COLUMNS is the v0.5 spelling
    if not names:
        raise UserError(f"{path}: PCD header has no FIELDS line")
    sizes, types = header.get("SIZE", []), header.get("TYPE", [])
    counts = header.get("COUNT", ["1"] * len(names))
    if not (len(sizes) == len(types) == len(counts) == len(names)):
        raise UserError(
            f"{path}: FIELDS, SIZE, TYPE and COUNT must have one entry per field ({len(names)}); "
            f"got {len(sizes)} SIZE, {len(types)} TYPE, {len(counts)} COUNT"
        )
    fields = []
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        valid_sizes = _FLOAT_SIZES if kind.upper() == "F" else _INT_SIZES
        if kind.upper() not in _TYPE_CODES or size not in valid_sizes:
            raise UserError(
                f"{path}: field {word(name)}: TYPE {word(kind)} SIZE {word(size)} is not a PCD type "
                "(F 4 / 8, I or U 1 / 2 / 4 / 8)"
            )
        if not (count.isascii() and count.isdigit() and len(count) <= 6 and 1 <= int(count) <= MAX_POINT_BYTES):
            raise UserError(f"{path}: field {word(name)}: COUNT {word(count)}: expected a count of at least 1")
        fields.append((name, np.dtype(f"<{_TYPE_CODES[kind.upper()]}{size}"), int(count)))
    return fields


def _header_int(path: Path, header: dict[str, list[str]], key: str, default: int | None = None) -> int:
    words = header.get(key)
    if words is None and default is not None:
        return default
    text = (words or [""])[0]
    if not (text.isascii() and text.isdigit() and len(text) <= 18):
        raise UserError(f"{path}: {key} {word(' '.join(words or []))}: expected a count of points >= 0")
    return int(text)


def _point_count(path: Path, header: dict[str, list[str]], max_points: int) -> int:
    if "WIDTH" not in header:
        raise UserError(f"{path}: PCD header has no WIDTH line")
    width = _header_int(path, header, "WIDTH")
    height = _header_int(path, header, "HEIGHT", 1)
    points = _header_int(path, header, "POINTS", width * height)
    if points != width * height:
        raise UserError(f"{path}: POINTS {points} is not WIDTH x HEIGHT = {width} x {height}")
    if points > max_points:
        raise UserError(
            f"{path}: POINTS {points}: more than the cloud limit of {max_points} points (raise it with max_points)"
        )
    return points


def _viewpoint(path: Path, header: dict[str, list[str]]) -> np.ndarray:
    words = header.get("VIEWPOINT", "0 0 0 1 0 0 0".split())
    try:
        values = np.array([float(v) for v in words])
    except ValueError:
        values = np.array([])
    if values.shape != (7,) or not np.isfinite(values).all():
        raise UserError(f"{path}: VIEWPOINT {word(' '.join(words))}: expected 7 numbers tx ty tz qw qx qy qz")
    return values


def record_dtype(fields: list[Field]) -> np.dtype:
    # Padding fields "_" may repeat, so each column gets a unique name here.
    return np.dtype([(f"f{i}", dtype, (count,)) for i, (_, dtype, count) in enumerate(fields)])

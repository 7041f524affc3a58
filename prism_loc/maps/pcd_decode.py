"""The bodies of PCD files: DATA ascii, binary and binary_compressed, decoded to one array per field.

- ascii: one point per line, values separated by spaces.
- binary: the points as packed little-endian records (array of structures).
- binary_compressed: uint32 compressed size, uint32 raw size, then LZF-compressed bytes of the points
  stored field by field (structure of arrays), as PCL's PCDWriter::writeBinaryCompressed lays them out.
Each decoder reads no more than the header's point count allows, and raises UserError naming the file.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from prism_loc.errors import UserError
from prism_loc.maps.lzf import MAX_EXPANSION as LZF_MAX_EXPANSION
from prism_loc.maps.lzf import lzf_decompress
from prism_loc.maps.pcd_header import Field, record_dtype, word
from prism_loc.yaml_safe import read_at_most

_ASCII_BYTES_PER_VALUE = 64  # an ascii body larger than this per value is refused before it is read
_ASCII_CHUNK = 1 << 22  # bytes of an ascii body split into words at a time
_WHITESPACE = re.compile(rb"\s")
_SPACE_BYTES = np.zeros(256, bool)
_SPACE_BYTES[list(b" \t\n\r\x0b\x0c")] = True  # what bytes.split() splits on


def _read_binary(path: Path, stream: BinaryIO, fields: list[Field], points: int) -> list[np.ndarray]:
    record = record_dtype(fields)
    body = read_at_most(stream, points * record.itemsize)
    if len(body) < points * record.itemsize:
        raise UserError(
            f"{path}: DATA binary truncated: {len(body)} bytes, expected {points} points x {record.itemsize} bytes"
        )
    table = np.frombuffer(body, dtype=record, count=points)
    return [table[f"f{i}"].copy() for i in range(len(fields))]


def _read_compressed(path: Path, stream: BinaryIO, fields: list[Field], points: int) -> list[np.ndarray]:
    sizes = read_at_most(stream, 8)
    if len(sizes) < 8:
        raise UserError(f"{path}: DATA binary_compressed truncated: no size words")
    packed, raw_size = struct.unpack("<II", sizes)
    expected = points * record_dtype(fields).itemsize
    if raw_size != expected:
        raise UserError(f"{path}: DATA binary_compressed: raw size {raw_size} bytes, expected {expected}")
    body = read_at_most(stream, packed)
    if len(body) < packed:
        raise UserError(f"{path}: DATA binary_compressed truncated: {len(body)} of {packed} compressed bytes")
    if raw_size > LZF_MAX_EXPANSION * packed:  # refused before the raw_size bytes are allocated
        raise UserError(
            f"{path}: DATA binary_compressed: {packed} compressed bytes cannot expand to the {raw_size} bytes "
            f"of {points} points (LZF expands at most {LZF_MAX_EXPANSION} times)"
        )
    try:
        raw = lzf_decompress(body, raw_size)
    except ValueError as exc:
        raise UserError(f"{path}: DATA binary_compressed: corrupt LZF data ({exc})") from None
    columns, offset = [], 0
    for _, dtype, count in fields:  # structure of arrays: all of field 0, then all of field 1, ...
        columns.append(np.frombuffer(raw, dtype=dtype, count=points * count, offset=offset).reshape(points, count))
        offset += points * count * dtype.itemsize
    return columns


def _count_words(text: bytes) -> int:
    space = _SPACE_BYTES[np.frombuffer(text, np.uint8)]
    return int(np.count_nonzero(~space[1:] & space[:-1])) + int(len(text) > 0 and not space[0])


def _ascii_column(path: Path, name: str, dtype: np.dtype, words: np.ndarray) -> np.ndarray:
    try:
        values = words.astype(np.float64 if dtype.kind == "f" else np.int64)
    except (ValueError, OverflowError):
        raise UserError(f"{path}: field {word(name)}: a value is not a number of TYPE {dtype.kind.upper()}") from None
    if dtype.kind in "iu" and values.size:
        info = np.iinfo(dtype)
        low, high = values.min(), values.max()
        if low < info.min or high > info.max:
            bad = low if low < info.min else high
            raise UserError(
                f"{path}: field {word(name)}: {bad} does not fit TYPE {dtype.kind.upper()} SIZE {dtype.itemsize}"
            )
    with np.errstate(over="ignore"):  # a float64 beyond float32's range is inf, as PCL's strtof gives
        return values.astype(dtype)


def _read_ascii(path: Path, stream: BinaryIO, fields: list[Field], points: int) -> list[np.ndarray]:
    width = sum(count for _, _, count in fields)
    limit = points * width * _ASCII_BYTES_PER_VALUE
    text = read_at_most(stream, limit + 1)
    if len(text) > limit:
        raise UserError(f"{path}: DATA ascii: more than {_ASCII_BYTES_PER_VALUE} bytes a value for {points} points")
    if len(text) < 2 * points * width - 1:  # each value takes a character and a separator: counted, not split
        words = _count_words(text)
        raise UserError(f"{path}: DATA ascii truncated: {words} values, expected {points} points x {width}")
    columns = [np.empty((points, count), dtype) for _, dtype, count in fields]
    done, pos, pending = 0, 0, []
    while pos < len(text):  # split a chunk at a time: a list of every word costs 40 bytes a word
        space = _WHITESPACE.search(text, min(pos + _ASCII_CHUNK, len(text)))
        end = space.start() if space else len(text)
        pending += text[pos:end].split()
        pos = end
        rows = len(pending) // width
        if done + rows > points:
            raise UserError(f"{path}: DATA ascii has extra values: more than {points} points x {width}")
        table = np.array(pending[: rows * width]).reshape(rows, width)
        start = 0
        for (name, dtype, count), column in zip(fields, columns, strict=True):
            column[done : done + rows] = _ascii_column(path, name, dtype, table[:, start : start + count])
            start += count
        done += rows
        del pending[: rows * width]
    if done < points or pending:
        what = "truncated" if done < points else "has extra values"
        values = done * width + len(pending)
        raise UserError(f"{path}: DATA ascii {what}: {values} values, expected {points} points x {width}")
    return columns


Decoder = Callable[[Path, BinaryIO, list[Field], int], list[np.ndarray]]  # -> per field (points, count)
DECODERS: dict[str, Decoder] = {"ascii": _read_ascii, "binary": _read_binary, "binary_compressed": _read_compressed}

"""PCD point cloud files (PCL's format, v0.7), read and written without PCL.

The header is text (Rusu, "The PCD (Point Cloud Data) file format", pointclouds.org): FIELDS, SIZE, TYPE,
COUNT per field, WIDTH x HEIGHT points, then `DATA ascii | binary | binary_compressed`.
- ascii: one point per line, values separated by spaces.
- binary: the points as packed little-endian records (array of structures).
- binary_compressed: uint32 compressed size, uint32 raw size, then LZF-compressed bytes of the points
  stored field by field (structure of arrays), as PCL's PCDWriter::writeBinaryCompressed lays them out.
Fields named `_` are PCL's padding and are skipped. Points with a non-finite x, y or z (PCL's "NaN
points" of non-dense clouds) are dropped and counted in `PcdCloud.dropped_nan`.
"""

from __future__ import annotations

import io
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from prism_loc.errors import UserError
from prism_loc.yaml_safe import read_at_most, regular_file, shown

DATA_KINDS = ("ascii", "binary", "binary_compressed")
_TYPE_CODES = {"F": "f", "I": "i", "U": "u"}  # PCD TYPE letter -> numpy kind


@dataclass
class PcdCloud:
    xyz: np.ndarray  # (M, 3) float32, m; non-finite points removed
    fields: dict[str, np.ndarray]  # every field of the file, in file order: (M,) or (M, count), file dtype
    data_format: str  # "ascii", "binary" or "binary_compressed"
    path: str
    dropped_nan: int = 0  # points removed because x, y or z was NaN or infinite
    viewpoint: np.ndarray = field(
        default_factory=lambda: np.array([0, 0, 0, 1, 0, 0, 0], float)
    )  # tx ty tz qw qx qy qz

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min (3,), max (3,)) of xyz, m."""
        return self.xyz.min(axis=0), self.xyz.max(axis=0)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


# ---------------------------------------------------------------------------------------------------------
# LZF (Lehmann's liblzf, lzf_d.c / lzf_c.c): a control byte c < 32 starts a run of c + 1 literal bytes;
# otherwise the top 3 bits are a length (7 = read one more length byte), the low 5 bits and the next byte
# an offset back into the output; the copy is length + 2 bytes and may overlap what it writes.


def lzf_decompress(data: bytes, raw_size: int) -> bytes:
    """Decompress an LZF stream that must expand to exactly `raw_size` bytes (ValueError otherwise)."""
    out = bytearray(raw_size)
    ip = op = 0
    end = len(data)
    try:
        while ip < end:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:
                length = ctrl + 1
                if ip + length > end or op + length > raw_size:
                    raise ValueError("literal run past the end")
                out[op : op + length] = data[ip : ip + length]
                ip += length
                op += length
                continue
            length = ctrl >> 5
            if length == 7:
                length += data[ip]
                ip += 1
            ref = op - ((ctrl & 0x1F) << 8) - data[ip] - 1
            ip += 1
            length += 2
            if ref < 0 or op + length > raw_size:
                raise ValueError("back reference outside the output")
            if ref + length <= op:
                out[op : op + length] = out[ref : ref + length]
            else:  # the copy overlaps its source: it repeats the last (op - ref) bytes
                pattern = bytes(out[ref:op])
                out[op : op + length] = (pattern * (length // len(pattern) + 1))[:length]
            op += length
    except IndexError:
        raise ValueError("stream ends inside a back reference") from None
    if op != raw_size:
        raise ValueError(f"stream expands to {op} bytes, header says {raw_size}")
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """A greedy LZF compressor (3-byte hash of the last position, as lzf_c.c); slow, for writing test files."""
    out = bytearray()
    last_seen: dict[bytes, int] = {}
    n = len(data)
    literal_start = i = 0

    def flush_literals(stop: int) -> None:
        start = literal_start
        while start < stop:
            run = min(32, stop - start)
            out.append(run - 1)
            out.extend(data[start : start + run])
            start += run

    while i + 2 < n:
        key = data[i : i + 3]
        ref = last_seen.get(key)
        last_seen[key] = i
        if ref is None or i - ref > 8192:  # offsets are 13 bits: 1..8192 bytes back
            i += 1
            continue
        length = 3
        longest = min(264, n - i)  # lengths are 3 bits + one byte: 3..264
        while length < longest and data[ref + length] == data[i + length]:
            length += 1
        flush_literals(i)
        offset, code = i - ref - 1, length - 2
        if code < 7:
            out.append((code << 5) | (offset >> 8))
        else:
            out.extend(((7 << 5) | (offset >> 8), code - 7))
        out.append(offset & 0xFF)
        i += length
        literal_start = i
    flush_literals(n)
    return bytes(out)


# ---------------------------------------------------------------------------------------------------------
# Reading. The header is checked, and every size it gives is checked against the file and the limits, before
# any point is allocated: a 175-byte file cannot make us allocate the 4 GB it claims.

MAX_CLOUD_POINTS = 50_000_000  # about 2 GB to read as x y z float32 (see read_pcd); `max_points` raises it
MAX_POINT_BYTES = 1 << 16  # one point's record; PCL's SHOT1344 descriptor is 5376 bytes
_HEAD_BYTES = 1 << 20  # the header (up to DATA) must fit in this
_LZF_MAX_EXPANSION = 88  # a 3-byte LZF back reference expands to at most 264 bytes (lzf_d.c), literals less
_ASCII_BYTES_PER_VALUE = 64  # an ascii body larger than this per value is refused before it is read
_ASCII_CHUNK = 1 << 22  # bytes of an ascii body split into words at a time
_FLOAT_SIZES = ("2", "4", "8")  # numpy has no 1-byte float; PCL writes 4 and 8
_INT_SIZES = ("1", "2", "4", "8")
_WHITESPACE = re.compile(rb"\s")
_SPACE_BYTES = np.zeros(256, bool)
_SPACE_BYTES[list(b" \t\n\r\x0b\x0c")] = True  # what bytes.split() splits on


def _word(text: str) -> str:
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


def _field_dtypes(path: Path, header: dict[str, list[str]]) -> list[tuple[str, np.dtype, int]]:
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
                f"{path}: field {_word(name)}: TYPE {_word(kind)} SIZE {_word(size)} is not a PCD type "
                "(F 4 / 8, I or U 1 / 2 / 4 / 8)"
            )
        if not (count.isascii() and count.isdigit() and len(count) <= 6 and 1 <= int(count) <= MAX_POINT_BYTES):
            raise UserError(f"{path}: field {_word(name)}: COUNT {_word(count)}: expected a count of at least 1")
        fields.append((name, np.dtype(f"<{_TYPE_CODES[kind.upper()]}{size}"), int(count)))
    return fields


def _header_int(path: Path, header: dict[str, list[str]], key: str, default: int | None = None) -> int:
    words = header.get(key)
    if words is None and default is not None:
        return default
    text = (words or [""])[0]
    if not (text.isascii() and text.isdigit() and len(text) <= 18):
        raise UserError(f"{path}: {key} {_word(' '.join(words or []))}: expected a count of points >= 0")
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
        raise UserError(f"{path}: VIEWPOINT {_word(' '.join(words))}: expected 7 numbers tx ty tz qw qx qy qz")
    return values


def _record_dtype(fields: list[tuple[str, np.dtype, int]]) -> np.dtype:
    # Padding fields "_" may repeat, so each column gets a unique name here.
    return np.dtype([(f"f{i}", dtype, (count,)) for i, (_, dtype, count) in enumerate(fields)])


def _read_binary(path: Path, stream: BinaryIO, fields, points: int) -> list[np.ndarray]:
    record = _record_dtype(fields)
    body = read_at_most(stream, points * record.itemsize)
    if len(body) < points * record.itemsize:
        raise UserError(
            f"{path}: DATA binary truncated: {len(body)} bytes, expected {points} points x {record.itemsize} bytes"
        )
    table = np.frombuffer(body, dtype=record, count=points)
    return [table[f"f{i}"].copy() for i in range(len(fields))]


def _read_compressed(path: Path, stream: BinaryIO, fields, points: int) -> list[np.ndarray]:
    sizes = read_at_most(stream, 8)
    if len(sizes) < 8:
        raise UserError(f"{path}: DATA binary_compressed truncated: no size words")
    packed, raw_size = struct.unpack("<II", sizes)
    expected = points * _record_dtype(fields).itemsize
    if raw_size != expected:
        raise UserError(f"{path}: DATA binary_compressed: raw size {raw_size} bytes, expected {expected}")
    body = read_at_most(stream, packed)
    if len(body) < packed:
        raise UserError(f"{path}: DATA binary_compressed truncated: {len(body)} of {packed} compressed bytes")
    if raw_size > _LZF_MAX_EXPANSION * packed:  # refused before the raw_size bytes are allocated
        raise UserError(
            f"{path}: DATA binary_compressed: {packed} compressed bytes cannot expand to the {raw_size} bytes "
            f"of {points} points (LZF expands at most {_LZF_MAX_EXPANSION} times)"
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
        raise UserError(f"{path}: field {_word(name)}: a value is not a number of TYPE {dtype.kind.upper()}") from None
    if dtype.kind in "iu" and values.size:
        info = np.iinfo(dtype)
        low, high = values.min(), values.max()
        if low < info.min or high > info.max:
            bad = low if low < info.min else high
            raise UserError(
                f"{path}: field {_word(name)}: {bad} does not fit TYPE {dtype.kind.upper()} SIZE {dtype.itemsize}"
            )
    with np.errstate(over="ignore"):  # a float64 beyond float32's range is inf, as PCL's strtof gives
        return values.astype(dtype)


def _read_ascii(path: Path, stream: BinaryIO, fields, points: int) -> list[np.ndarray]:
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


def read_pcd(path: str | Path, max_points: int = MAX_CLOUD_POINTS) -> PcdCloud:
    """Read a PCD file; raises UserError naming the file for a bad header, truncated data or no x/y/z.

    A cloud of more than `max_points` points is refused from its header. Reading holds the file's point
    bytes, a copy of every field and xyz (about 40 bytes a point for x y z float32, 60 with NaN points to
    drop); the cloud keeps its fields and xyz (24 bytes a point).
    """
    path = Path(path)
    regular_file(path, "PCD file")
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise UserError(f"{path}: PCD file: cannot be opened ({exc.strerror or exc})") from None
    with stream:
        header, offset = _parse_header(path, stream.read(_HEAD_BYTES))
        kind = (header["DATA"] or [""])[0].lower()
        if kind not in DATA_KINDS:
            raise UserError(f"{path}: DATA {shown(kind)}: expected one of {', '.join(DATA_KINDS)}")
        fields = _field_dtypes(path, header)
        if _record_dtype(fields).itemsize > MAX_POINT_BYTES:
            raise UserError(f"{path}: SIZE x COUNT: a point of more than {MAX_POINT_BYTES} bytes")
        points = _point_count(path, header, max_points)
        viewpoint = _viewpoint(path, header)
        stream.seek(offset)
        reader = {"ascii": _read_ascii, "binary": _read_binary, "binary_compressed": _read_compressed}[kind]
        columns = reader(path, stream, fields, points)
    named = {
        name: col if count > 1 else col.reshape(points) for (name, _, count), col in zip(fields, columns, strict=True)
    }
    named.pop("_", None)
    missing = [axis for axis in "xyz" if axis not in named or named[axis].ndim != 1]
    if missing:
        raise UserError(
            f"{path}: FIELDS {_word(' '.join(header.get('FIELDS', [])))}: expected scalar fields x, y and z"
        )
    xyz = np.empty((points, 3), np.float32)
    for i, axis in enumerate("xyz"):
        xyz[:, i] = named[axis]
    keep = np.isfinite(xyz).all(axis=1)
    dropped = int(points - np.count_nonzero(keep))
    if dropped:
        xyz = xyz[keep]
        named = {name: values[keep] for name, values in named.items()}
    return PcdCloud(
        xyz=xyz,
        fields=named,
        data_format=kind,
        path=str(path),
        dropped_nan=dropped,
        viewpoint=viewpoint,
    )


# ---------------------------------------------------------------------------------------------------------
# Writing


def write_pcd(
    path: str | Path,
    xyz: np.ndarray | PcdCloud,
    fields: dict[str, np.ndarray] | None = None,
    data_format: str = "binary",
) -> Path:
    """Write (M, 3) points (float32) and extra per-point fields ((M,) or (M, count)) as a PCD v0.7 file.

    `x`, `y`, `z` in `fields` are ignored: `xyz` is what is written. A `PcdCloud` may stand for xyz + fields.
    """
    if isinstance(xyz, PcdCloud):
        fields = xyz.fields if fields is None else fields
        xyz = xyz.xyz
    if data_format not in DATA_KINDS:
        raise ValueError(f"data_format {data_format!r}: expected one of {', '.join(DATA_KINDS)}")
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    points = xyz.shape[0]
    columns = [("x", xyz[:, 0:1]), ("y", xyz[:, 1:2]), ("z", xyz[:, 2:3])]
    for name, values in (fields or {}).items():
        if name in ("x", "y", "z"):
            continue
        values = np.asarray(values)
        if values.shape[0] != points or values.ndim not in (1, 2):
            raise ValueError(f"field {name}: shape {values.shape}, expected ({points},) or ({points}, count)")
        columns.append((name, values.reshape(points, -1)))
    header = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(name for name, _ in columns),
        "SIZE " + " ".join(str(v.dtype.itemsize) for _, v in columns),
        "TYPE " + " ".join({"f": "F", "i": "I", "u": "U"}[v.dtype.kind] for _, v in columns),
        "COUNT " + " ".join(str(v.shape[1]) for _, v in columns),
        f"WIDTH {points}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {points}",
        f"DATA {data_format}",
    ]
    blob = io.BytesIO()
    blob.write(("\n".join(header) + "\n").encode("ascii"))
    if data_format == "ascii":
        # %.9g and %.17g print float32 and float64 values that parse back to the same bits.
        formats = [{"f": "%.9g" if v.dtype.itemsize <= 4 else "%.17g"}.get(v.dtype.kind, "%d") for _, v in columns]
        table = np.empty((points, 0), dtype=object)
        line_formats = []
        for (_, values), fmt in zip(columns, formats, strict=True):
            table = np.hstack([table, values.astype(object)])
            line_formats += [fmt] * values.shape[1]
        np.savetxt(blob, table, fmt=line_formats, delimiter=" ")
    elif data_format == "binary":
        record = np.dtype([(f"f{i}", v.dtype.newbyteorder("<"), (v.shape[1],)) for i, (_, v) in enumerate(columns)])
        table = np.empty(points, dtype=record)
        for i, (_, values) in enumerate(columns):
            table[f"f{i}"] = values
        blob.write(table.tobytes())
    else:
        raw = b"".join(np.ascontiguousarray(v.astype(v.dtype.newbyteorder("<"))).tobytes() for _, v in columns)
        packed = lzf_compress(raw)
        blob.write(struct.pack("<II", len(packed), len(raw)) + packed)
    path = Path(path)
    path.write_bytes(blob.getvalue())
    return path

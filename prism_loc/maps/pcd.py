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
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from prism_loc.errors import UserError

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
# Reading


def _parse_header(path: Path, blob: bytes) -> tuple[dict[str, list[str]], int]:
    """Header keys -> their words, and the offset of the first data byte."""
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        newline = blob.find(b"\n", offset)
        if newline < 0:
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
        raise UserError(f"{path}: FIELDS, SIZE, TYPE and COUNT must have one entry per field ({len(names)})")
    fields = []
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        if kind.upper() not in _TYPE_CODES or size not in ("1", "2", "4", "8") or not count.isdigit():
            raise UserError(f"{path}: field {name}: TYPE {kind} SIZE {size} COUNT {count} is not a PCD type")
        fields.append((name, np.dtype(f"<{_TYPE_CODES[kind.upper()]}{size}"), int(count)))
    return fields


def _point_count(path: Path, header: dict[str, list[str]]) -> int:
    try:
        width = int(header["WIDTH"][0])
        height = int(header.get("HEIGHT", ["1"])[0])
        points = int(header.get("POINTS", [str(width * height)])[0])
    except (KeyError, IndexError, ValueError):
        raise UserError(f"{path}: WIDTH, HEIGHT and POINTS must be integers") from None
    if points != width * height:
        raise UserError(f"{path}: POINTS {points} is not WIDTH x HEIGHT = {width} x {height}")
    return points


def _record_dtype(fields: list[tuple[str, np.dtype, int]]) -> np.dtype:
    # Padding fields "_" may repeat, so each column gets a unique name here.
    return np.dtype([(f"f{i}", dtype, (count,)) for i, (_, dtype, count) in enumerate(fields)])


def _read_ascii(path: Path, body: bytes, fields, points: int) -> list[np.ndarray]:
    width = sum(count for _, _, count in fields)
    tokens = body.split()
    if len(tokens) != points * width:
        what = "truncated" if len(tokens) < points * width else "has extra values"
        raise UserError(f"{path}: DATA ascii {what}: {len(tokens)} values, expected {points} points x {width}")
    table = np.array(tokens).reshape(points, width)
    columns, start = [], 0
    for name, dtype, count in fields:
        try:
            columns.append(table[:, start : start + count].astype(np.float64 if dtype.kind == "f" else np.int64))
        except ValueError:
            raise UserError(f"{path}: field {name}: a value is not a number of TYPE {dtype.kind.upper()}") from None
        columns[-1] = columns[-1].astype(dtype)
        start += count
    return columns


def _read_binary(path: Path, body: bytes, fields, points: int) -> list[np.ndarray]:
    record = _record_dtype(fields)
    if len(body) < points * record.itemsize:
        raise UserError(
            f"{path}: DATA binary truncated: {len(body)} bytes, expected {points} points x {record.itemsize} bytes"
        )
    table = np.frombuffer(body, dtype=record, count=points)
    return [table[f"f{i}"].copy() for i in range(len(fields))]


def _read_compressed(path: Path, body: bytes, fields, points: int) -> list[np.ndarray]:
    if len(body) < 8:
        raise UserError(f"{path}: DATA binary_compressed truncated: no size words")
    packed, raw_size = struct.unpack("<II", body[:8])
    expected = points * _record_dtype(fields).itemsize
    if raw_size != expected:
        raise UserError(f"{path}: DATA binary_compressed: raw size {raw_size} bytes, expected {expected}")
    if len(body) - 8 < packed:
        raise UserError(f"{path}: DATA binary_compressed truncated: {len(body) - 8} of {packed} compressed bytes")
    try:
        raw = lzf_decompress(body[8 : 8 + packed], raw_size)
    except ValueError as exc:
        raise UserError(f"{path}: DATA binary_compressed: corrupt LZF data ({exc})") from None
    columns, offset = [], 0
    for _, dtype, count in fields:  # structure of arrays: all of field 0, then all of field 1, ...
        columns.append(np.frombuffer(raw, dtype=dtype, count=points * count, offset=offset).reshape(points, count))
        offset += points * count * dtype.itemsize
    return columns


def read_pcd(path: str | Path) -> PcdCloud:
    """Read a PCD file; raises UserError naming the file for a bad header, truncated data or no x/y/z."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: PCD file not found")
    blob = path.read_bytes()
    header, offset = _parse_header(path, blob)
    kind = (header["DATA"] or [""])[0].lower()
    if kind not in DATA_KINDS:
        raise UserError(f"{path}: DATA {kind!r}: expected one of {', '.join(DATA_KINDS)}")
    fields = _field_dtypes(path, header)
    points = _point_count(path, header)
    reader = {"ascii": _read_ascii, "binary": _read_binary, "binary_compressed": _read_compressed}[kind]
    columns = reader(path, blob[offset:], fields, points)
    named = {
        name: col if count > 1 else col.reshape(points) for (name, _, count), col in zip(fields, columns, strict=True)
    }
    named.pop("_", None)
    missing = [axis for axis in "xyz" if axis not in named or named[axis].ndim != 1]
    if missing:
        raise UserError(f"{path}: FIELDS {' '.join(header.get('FIELDS', []))}: expected scalar fields x, y and z")
    xyz = np.stack([named["x"], named["y"], named["z"]], axis=1).astype(np.float32)
    keep = np.isfinite(xyz).all(axis=1)
    viewpoint = np.array([float(v) for v in header.get("VIEWPOINT", "0 0 0 1 0 0 0".split())])
    return PcdCloud(
        xyz=xyz[keep],
        fields={name: values[keep] for name, values in named.items()},
        data_format=kind,
        path=str(path),
        dropped_nan=int(points - np.count_nonzero(keep)),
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

"""PCD point cloud files (PCL's format, v0.7), read and written without PCL.

The header is text (Rusu, "The PCD (Point Cloud Data) file format", pointclouds.org), checked in
`pcd_header`; the body is `DATA ascii | binary | binary_compressed`, decoded in `pcd_decode` (LZF in `lzf`).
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
from prism_loc.maps.lzf import lzf_compress
from prism_loc.maps.pcd_decode import DECODERS
from prism_loc.maps.pcd_header import DATA_KINDS, MAX_CLOUD_POINTS, read_header, word
from prism_loc.yaml_safe import regular_file

__all__ = ["DATA_KINDS", "MAX_CLOUD_POINTS", "PcdCloud", "read_pcd", "write_pcd"]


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
        header = read_header(path, stream, max_points)
        points, fields = header.points, header.fields
        columns = DECODERS[header.data_format](path, stream, fields, points)
    named = {
        name: col if count > 1 else col.reshape(points) for (name, _, count), col in zip(fields, columns, strict=True)
    }
    named.pop("_", None)
    missing = [axis for axis in "xyz" if axis not in named or named[axis].ndim != 1]
    if missing:
        raise UserError(
            f"{path}: FIELDS {word(' '.join(header.words.get('FIELDS', [])))}: expected scalar fields x, y and z"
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
        data_format=header.data_format,
        path=str(path),
        dropped_nan=dropped,
        viewpoint=header.viewpoint,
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

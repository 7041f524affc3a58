"""sensor_msgs/PointCloud2 <-> `messages.PointCloud`, vectorised with numpy structured dtypes.

A PointCloud2 is a byte blob of `height * width` points, `point_step` bytes each (rows `row_step` bytes
apart), described by a list of PointFields (name, byte offset, datatype, count); see the message
definition in sensor_msgs/msg/PointCloud2.msg and the reader in sensor_msgs_py/point_cloud2.py, which
builds the same structured dtype. Padding bytes between fields and at the end of a point are skipped
by giving the dtype explicit offsets and `itemsize=point_step`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from prism_loc.errors import UserError
from prism_loc.messages import PointCloud

# sensor_msgs/msg/PointField datatype constants -> numpy scalar type codes (PointField.msg).
POINT_FIELD_TYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32, FLOAT64 = 7, 8

# Names drivers give the per-point time: velodyne_pointcloud "time" (float32 s relative to the
# stamp), ouster-ros "t" (uint32 ns relative), hesai / robosense / livox "timestamp" (absolute).
TIME_FIELD_NAMES = ("time", "t", "timestamp")
INTENSITY_FIELD_NAMES = ("intensity",)
ABSOLUTE_TIME_S = 1.0e6  # s; a per-point time beyond ~11 days from zero is an absolute clock reading
ABSOLUTE_TIME_NS = 1.0e15  # a value this large can only be nanoseconds since the epoch


def point_dtype(fields: list[Any], point_step: int, is_bigendian: bool, topic: str = "") -> np.dtype:
    """The structured dtype of one point: every scalar field at its offset, itemsize `point_step`."""
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in fields:
        code = POINT_FIELD_TYPES.get(int(f.datatype))
        if code is None:
            raise UserError(f"PointCloud2 on {topic or '?'}: field {f.name!r} has unknown datatype {f.datatype}")
        if f.name in names or not f.name:
            continue  # some drivers repeat a field or leave padding fields unnamed; the first wins
        names.append(f.name)
        count = int(getattr(f, "count", 1) or 1)
        formats.append((order + code, (count,)) if count > 1 else order + code)
        offsets.append(int(f.offset))
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(point_step)})
    except ValueError as exc:
        raise UserError(f"PointCloud2 on {topic or '?'}: fields do not fit in point_step {point_step} ({exc})") from exc


def _stamp_relative_time(values: np.ndarray, stamp: float) -> np.ndarray:
    """Per-point times as float64 s relative to the header stamp, whatever convention the driver used."""
    t = values.astype(np.float64)
    if np.issubdtype(values.dtype, np.integer):
        t = t * 1e-9  # integer time fields are nanoseconds (ouster-ros "t")
    if t.size:
        peak = float(np.max(np.abs(t)))
        if peak > ABSOLUTE_TIME_NS:
            return t * 1e-9 - stamp
        if peak > ABSOLUTE_TIME_S:
            return t - stamp
    return t


def cloud_from_ros(obj: Any, stamp: float, frame_id: str, topic: str = "") -> PointCloud:
    """A decoded PointCloud2 -> PointCloud; points with a non-finite x, y or z are dropped."""
    height, width = int(obj.height), int(obj.width)
    point_step, row_step = int(obj.point_step), int(obj.row_step)
    dtype = point_dtype(list(obj.fields), point_step, bool(obj.is_bigendian), topic)
    for axis in ("x", "y", "z"):
        if axis not in dtype.names:
            raise UserError(f"PointCloud2 on {topic or '?'}: no {axis!r} field (fields: {', '.join(dtype.names)})")
    if isinstance(obj.data, bytes | bytearray | memoryview):
        raw = np.frombuffer(obj.data, dtype=np.uint8)
    else:  # rosbags gives a numpy uint8 array, hand-made messages may give a list
        raw = np.asarray(obj.data, dtype=np.uint8).reshape(-1)
    n = height * width
    if n and (row_step < width * point_step):
        raise UserError(f"PointCloud2 on {topic or '?'}: row_step {row_step} < width {width} * point_step {point_step}")
    needed = (height - 1) * row_step + width * point_step if n else 0  # bytes
    if raw.size < needed:
        raise UserError(
            f"PointCloud2 on {topic or '?'}: {raw.size} data bytes, expected {height} rows of {row_step} bytes"
        )
    if height > 1 and row_step != width * point_step:
        # Rows padded beyond width * point_step: keep the used part of each row.
        raw = raw[: height * row_step].reshape(height, row_step)[:, : width * point_step].reshape(-1)
    points = raw[: n * point_step].view(dtype) if n else np.zeros(0, dtype=dtype)
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=-1).astype(np.float32)
    keep = np.isfinite(xyz).all(axis=1)
    intensity = time = None
    name = next((f for f in INTENSITY_FIELD_NAMES if f in dtype.names), None)
    if name is not None:
        intensity = points[name][keep].astype(np.float32)
    name = next((f for f in TIME_FIELD_NAMES if f in dtype.names), None)
    if name is not None:
        time = _stamp_relative_time(points[name][keep], stamp)
    return PointCloud(stamp=stamp, frame_id=frame_id, xyz=xyz[keep], intensity=intensity, time=time)


def cloud_to_ros_fields(cloud: PointCloud) -> dict[str, Any]:
    """The PointCloud2 fields (without header) of a cloud: x y z float32, intensity float32, time float64 s."""
    layout = [("x", FLOAT32, "<f4"), ("y", FLOAT32, "<f4"), ("z", FLOAT32, "<f4")]
    if cloud.intensity is not None:
        layout.append(("intensity", FLOAT32, "<f4"))
    if cloud.time is not None:
        layout.append(("time", FLOAT64, "<f8"))
    dtype = np.dtype([(name, code) for name, _, code in layout])  # packed, little endian
    xyz = np.asarray(cloud.xyz, dtype=np.float32).reshape(-1, 3)
    points = np.zeros(len(xyz), dtype=dtype)
    points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if cloud.intensity is not None:
        points["intensity"] = cloud.intensity
    if cloud.time is not None:
        points["time"] = cloud.time
    fields = [
        {"name": name, "offset": dtype.fields[name][1], "datatype": datatype, "count": 1}
        for name, datatype, _ in layout
    ]
    return {
        "height": 1,
        "width": len(points),
        "fields": fields,
        "is_bigendian": False,
        "point_step": dtype.itemsize,
        "row_step": dtype.itemsize * len(points),
        "data": points.view(np.uint8).reshape(-1),
        "is_dense": True,
    }

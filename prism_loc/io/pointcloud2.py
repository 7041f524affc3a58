"""sensor_msgs/PointCloud2 <-> `messages.PointCloud`, vectorised with numpy structured dtypes.

A PointCloud2 is a byte blob of `height * width` points, `point_step` bytes each, rows `row_step` bytes
apart, described by PointFields (name, byte offset, datatype, count); see sensor_msgs/msg/PointCloud2.msg
and sensor_msgs_py/point_cloud2.py, which builds the same structured dtype. The reader views the blob as a
strided (height, width) array of a dtype holding only the fields it reads (x y z, intensity, the time
field) at their offsets with `itemsize = point_step`: padding inside a point and at the end of each row is
skipped without a copy. `is_bigendian` is honoured (numpy reads '>f4'); the output is native-endian.

Points kept: every x, y, z finite (after the cast to float32, so a float64 beyond float32's range counts as
non-finite) and not exactly (0, 0, 0): ouster-ros and others write "no return" as a zero point, velodyne
and PCL as NaN. Both are dropped and counted in `PointCloud.dropped_zero` / `dropped_nonfinite`, whatever
`is_dense` says (drivers set it carelessly).

The per-point time is the first field named `time`, `t`, `timestamp`, `time_stamp` or `offset_time`
(velodyne_pointcloud float32 s relative; ouster-ros uint32 ns relative; hesai / robosense float64 s
absolute; livox_ros_driver2 float64 ns absolute `timestamp`, uint32 ns relative `offset_time`). Its unit and
whether it counts from the header stamp or is an absolute clock reading are detected from the dtype and the
values of the kept points, with W = MAX_SWEEP_S = 1 s as the longest sweep; the first rule that fits wins:
  1. relative in the dtype's natural unit (float: s, integer: ns): every |value * unit| <= W;
  2. absolute, units tried s, ms, us, ns: every |value * unit - stamp| <= W. Tried only when |stamp| > 2 W,
     since near a zero stamp (a simulator clock) absolute and relative cannot be told apart;
  3. relative in another unit, coarsest first (s, ms, us, ns): a float field in ms or us.
No rule fitting (float32 epoch seconds, whose 128 s resolution cannot place a point in a sweep; garbage)
is a BadMessage that says to pass the convention. Not detectable, hence read wrongly, without an override:
integer microseconds relative (read as ns), and an absolute field with a stamp within 2 s of zero.
`time_field=`, `time_unit=` ('s', 'ms', 'us', 'ns') and `time_relative=` override the detection; one given
alone restricts the rules above; unit and relative both given are used as they are. `time_field=""` reads
no time. `PointCloud.time` is float64 s relative to the stamp. (PointField has no 64-bit integer type, so an
absolute time is a float64 in practice.)

A malformed cloud raises `BadMessage` (one line: topic, stamp, field), never another exception, and is
checked before anything is allocated: fields past point_step, unknown datatypes, x y z or time with a
count other than 1, integer x y z, rows shorter than width * point_step, data shorter than
height * row_step, non-finite times.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from prism_loc.errors import BadMessage
from prism_loc.messages import PointCloud
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.io.pointcloud2_numba")
# use_numba(True): x, y, z of '<f4' fields by pointcloud2_numba's one pass (the default); False: numpy, the reference
use_numba = _switch.use

# sensor_msgs/msg/PointField datatype constants -> numpy scalar type codes (PointField.msg).
POINT_FIELD_TYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32, FLOAT64 = 7, 8
_TYPE_NAMES = {"i1": "int8", "u1": "uint8", "i2": "int16", "u2": "uint16", "i4": "int32", "u4": "uint32"}
_TYPE_NAMES |= {"f4": "float32", "f8": "float64"}
TIME_FIELD_NAMES = ("time", "t", "timestamp", "time_stamp", "offset_time")
INTENSITY_FIELD_NAMES = ("intensity",)
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9}  # per second (exact in float64)
MAX_SWEEP_S = 1.0  # s; the longest sweep a per-point time may span from the stamp (spinning lidars: 0.05-0.2 s)


@dataclass(frozen=True)
class TimeConvention:
    """How a cloud's per-point time field was read."""

    field: str
    unit: str  # 's', 'ms', 'us' or 'ns'
    relative: bool  # True: counts from the header stamp; False: an absolute reading of the stamp's clock
    detected: bool  # False when both unit and relative were given by the caller

    def __str__(self) -> str:
        how = "detected" if self.detected else "given"
        return f"{self.field} in {self.unit}, {'relative to the stamp' if self.relative else 'absolute'} ({how})"


class DecodedCloud(NamedTuple):
    cloud: PointCloud
    time: TimeConvention | None  # None: no time field read


def cloud_from_ros(
    obj: Any,
    stamp: float,
    frame_id: str,
    topic: str = "",
    *,
    time_field: str | None = None,
    time_unit: str | None = None,
    time_relative: bool | None = None,
) -> PointCloud:
    """A decoded PointCloud2 -> PointCloud (see the module docstring for what is kept and how time is read)."""
    return decode_pointcloud2(
        obj, stamp, frame_id, topic, time_field=time_field, time_unit=time_unit, time_relative=time_relative
    ).cloud


def decode_pointcloud2(
    obj: Any,
    stamp: float,
    frame_id: str,
    topic: str = "",
    *,
    time_field: str | None = None,
    time_unit: str | None = None,
    time_relative: bool | None = None,
) -> DecodedCloud:
    """`cloud_from_ros`, also returning how the time field was read."""

    def bad(what: str) -> BadMessage:
        return BadMessage(f"PointCloud2 on {topic or '?'}: {what} (stamp {stamp:.6f} s)")

    if time_unit is not None and time_unit not in TIME_UNITS:
        raise ValueError(f"time_unit must be one of {', '.join(TIME_UNITS)}, not {time_unit!r}")
    try:
        height, width = _count(obj.height, "height", bad), _count(obj.width, "width", bad)
        point_step, row_step = _count(obj.point_step, "point_step", bad), _count(obj.row_step, "row_step", bad)
        fields = _fields(obj.fields, point_step, bad)
        raw = _bytes(obj.data, bad)
        big = bool(obj.is_bigendian)
    except AttributeError as exc:
        raise bad(f"not a PointCloud2 ({exc})") from exc
    for axis in ("x", "y", "z"):
        if axis not in fields:
            raise bad(f"no {axis!r} field (fields: {', '.join(fields)})")
        if fields[axis][1] not in ("f4", "f8"):
            raise bad(f"field {axis!r} is {_TYPE_NAMES[fields[axis][1]]}, expected float32 or float64")
    if time_field is None:
        time_field = next((name for name in TIME_FIELD_NAMES if name in fields), "")
    elif time_field and time_field not in fields:
        raise bad(f"no time field {time_field!r} (fields: {', '.join(fields)})")
    intensity_field = next((name for name in INTENSITY_FIELD_NAMES if name in fields), "")
    for name in ("x", "y", "z", time_field):
        if name and fields[name][2] != 1:
            raise bad(f"field {name!r} has count {fields[name][2]}, expected 1")
    if intensity_field and fields[intensity_field][2] != 1:
        intensity_field = ""  # not a per-point scalar: not read
    if height * width and row_step < width * point_step:
        raise bad(f"row_step {row_step} < width {width} * point_step {point_step}")
    if raw.size < height * row_step:  # bytes; checked before any array of `height * width` is made
        raise bad(f"{raw.size} data bytes, expected {height} rows of {row_step} bytes")

    read = [name for name in dict.fromkeys(("x", "y", "z", intensity_field, time_field)) if name]
    order = ">" if big else "<"
    try:
        dtype = np.dtype(
            {
                "names": read,
                "formats": [order + fields[name][1] for name in read],
                "offsets": [fields[name][0] for name in read],
                "itemsize": point_step,
            }
        )
    except ValueError as exc:  # numpy's own limits (an itemsize beyond what it allows)
        raise bad(f"point_step {point_step} cannot describe a point ({exc})") from exc
    if height * width:
        points = np.ndarray((height, width), dtype, buffer=raw, strides=(row_step, point_step)).reshape(-1)
    else:
        points = np.zeros(0, dtype)
    offsets = [fields[axis][0] for axis in "xyz"]
    kernels = _switch.kernels() if height * width else None
    if kernels is not None and _words_layout(fields, offsets, point_step, row_step, big):
        words = raw[: raw.size - raw.size % 4].view(np.float32)
        xyz, keep, dropped_zero, dropped_nonfinite = kernels.xyz_kept(
            words, height, width, row_step // 4, point_step // 4, *(o // 4 for o in offsets)
        )
    else:
        xyz, keep, dropped_zero, dropped_nonfinite = _xyz_kept(points)
    with np.errstate(over="ignore", invalid="ignore"):
        intensity = points[intensity_field][keep].astype(np.float32) if intensity_field else None
    time = convention = None
    if time_field:
        time, convention = _relative_time(points[time_field][keep], time_field, stamp, time_unit, time_relative, bad)
    cloud = PointCloud(stamp, frame_id, xyz, intensity, time, int(dropped_zero), int(dropped_nonfinite))
    return DecodedCloud(cloud, convention)


def _words_layout(fields: dict, offsets: list[int], point_step: int, row_step: int, big: bool) -> bool:
    """Whether x, y, z are '<f4' at 4-byte multiples on a little-endian machine: the kernel's float32 view."""
    if big or sys.byteorder != "little" or point_step % 4 or row_step % 4 or any(o % 4 for o in offsets):
        return False
    return all(fields[axis][1] == "f4" for axis in "xyz")


def _xyz_kept(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """(xyz (M, 3) float32, the kept points (M,) bool mask, zero points, non-finite points) by numpy."""
    # x, y, z as rows of a (3, N) array: the checks reduce across 3 long rows, not along N rows of 3 (numpy's
    # reduction over a short last axis cost half of reading a 16-ring cloud, issue 22); the same float32 values.
    columns = np.empty((3, len(points)), np.float32)
    with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32's range -> inf: dropped below
        for row, axis in zip(columns, "xyz", strict=True):
            row[...] = points[axis]
        finite = np.isfinite(columns[0]) & np.isfinite(columns[1]) & np.isfinite(columns[2])
        nonzero = (columns[0] != 0.0) | (columns[1] != 0.0) | (columns[2] != 0.0)
        keep = finite & nonzero
    # (M, 3), C order, filled by column: 4x cheaper than copying columns[:, keep].T (issue 22)
    xyz = np.empty((int(np.count_nonzero(keep)), 3), np.float32)
    for column, row in enumerate(columns):
        xyz[:, column] = row[keep]
    return xyz, keep, int(np.count_nonzero(finite & ~nonzero)), int(np.count_nonzero(~finite))


def _count(value: Any, name: str, bad: Any) -> int:
    try:
        n = int(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise bad(f"{name} {value!r} is not an integer") from exc
    if n < 0:
        raise bad(f"{name} {n} is negative")
    return n


def _fields(fields: Any, point_step: int, bad: Any) -> dict[str, tuple[int, str, int]]:
    """name -> (offset, numpy type code, count); the first of repeated names wins, unnamed fields are padding."""
    out: dict[str, tuple[int, str, int]] = {}
    for f in list(fields):
        name = str(f.name)
        code = POINT_FIELD_TYPES.get(_count(f.datatype, f"field {name!r} datatype", bad))
        if code is None:
            raise bad(f"field {name!r} has unknown datatype {f.datatype}")
        offset = _count(f.offset, f"field {name!r} offset", bad)
        count = _count(getattr(f, "count", 1), f"field {name!r} count", bad)
        end = offset + count * np.dtype(code).itemsize
        if end > point_step:
            raise bad(
                f"fields do not fit in point_step {point_step}: {name!r} ({count} x {_TYPE_NAMES[code]} at offset "
                f"{offset}) ends at byte {end}"
            )
        if name and name not in out:
            out[name] = (offset, code, count)
    return out


def _bytes(data: Any, bad: Any) -> np.ndarray:
    """The data blob as a flat uint8 array without a copy when it is bytes or a uint8 array."""
    if isinstance(data, bytes | bytearray | memoryview):
        return np.frombuffer(data, dtype=np.uint8)
    try:  # rosbags gives a numpy uint8 array, hand-made messages may give a list
        raw = np.asarray(data, dtype=np.uint8)
    except (TypeError, ValueError, OverflowError) as exc:
        raise bad(f"data is not a byte array ({exc})") from exc
    return np.ascontiguousarray(raw.reshape(-1))


def _relative_time(
    values: np.ndarray, name: str, stamp: float, unit: str | None, relative: bool | None, bad: Any
) -> tuple[np.ndarray, TimeConvention]:
    """(M,) float64 s relative to the stamp, and the convention read (rules in the module docstring)."""
    is_int = np.issubdtype(values.dtype, np.integer)
    v = values.astype(np.float64)
    if not np.isfinite(v).all():
        raise bad(f"time field {name!r} has {np.count_nonzero(~np.isfinite(v))} non-finite values")
    if unit is not None and relative is not None:
        chosen, detected = (unit, relative), False
    else:
        natural = "ns" if is_int else "s"
        lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
        candidates = [(natural, True)] + [(u, False) for u in TIME_UNITS]
        candidates += [(u, True) for u in TIME_UNITS if u != natural]
        candidates = [(u, r) for u, r in candidates if unit in (None, u) and relative in (None, r)]
        if relative is None and abs(stamp) <= 2 * MAX_SWEEP_S:
            candidates = [(u, r) for u, r in candidates if r]
        origin = {True: 0.0, False: stamp}  # s; where the times of each reading lie
        fits = [
            (u, r)
            for u, r in candidates
            if max(abs(lo / TIME_UNITS[u] - origin[r]), abs(hi / TIME_UNITS[u] - origin[r])) <= MAX_SWEEP_S
        ]
        if not fits:
            given = f" as {unit}" if unit else ""
            raise bad(
                f"time field {name!r} ({values.dtype}, {lo:.6g} .. {hi:.6g}) read{given} is neither within "
                f"{MAX_SWEEP_S:g} s of 0 nor of the stamp; pass time_unit= and time_relative="
            )
        chosen, detected = fits[0], True
    unit, relative = chosen
    per_s = TIME_UNITS[unit]
    # Absolute: one rounding of the difference, not of two large products (float64 holds epoch ns to 256 ns).
    t = v / per_s if relative else (v - stamp * per_s) / per_s
    if not np.isfinite(t).all():
        raise bad(f"time field {name!r} read as {unit} gives non-finite times")
    return t, TimeConvention(name, unit, relative, detected)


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

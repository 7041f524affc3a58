"""PointCloud2 as drivers publish it: padded and organized layouts, float64, big endian, zero and NaN points
dropped and counted, every per-point time convention, malformed clouds refused with one BadMessage line; the
real Ouster OS1-128 scans; and a property test: any layout decodes to finite non-zero points or BadMessage."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from prism_loc.errors import BadMessage
from prism_loc.io.log_reader import open_log
from prism_loc.io.pointcloud2 import TimeConvention, cloud_from_ros, decode_pointcloud2

CODES = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}  # PointField datatypes
EPOCH = 1_700_000_000.25  # s, a Unix-time stamp


def make_cloud(layout, values, point_step, height=1, row_pad=0, big=False, fields=None):
    """A PointCloud2-like object: `layout` [(name, offset, code)], `values` {name: (height*width,) array}."""
    order = ">" if big else "<"
    dtype = np.dtype(
        {
            "names": [n for n, _, _ in layout],
            "formats": [order + c for _, _, c in layout],
            "offsets": [o for _, o, _ in layout],
            "itemsize": point_step,
        }
    )
    n = len(next(iter(values.values())))
    pts = np.zeros(n, dtype)
    for name, v in values.items():
        pts[name] = v
    width = n // height
    rows = pts.view(np.uint8).reshape(height, width * point_step)
    data = np.concatenate([rows, np.full((height, row_pad), 0xCD, np.uint8)], axis=1).tobytes()
    if fields is None:
        fields = [SimpleNamespace(name=nm, offset=o, datatype=CODES[c], count=1) for nm, o, c in layout]
    return SimpleNamespace(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big,
        point_step=point_step,
        row_step=width * point_step + row_pad,
        data=data,
        is_dense=False,
    )


XYZ = [("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4")]


def xyz_values(n: int) -> dict[str, np.ndarray]:
    p = np.arange(3 * n, dtype=np.float64).reshape(n, 3) * 0.5 + 1.0  # 1.0, 1.5, 2.0, ...: never zero
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}


def test_organized_cloud_with_point_and_row_padding_drops_zero_and_nan_points_and_counts_them() -> None:
    # ouster-ros-like: x y z f4, 4 pad bytes, intensity f4 at 16, t u4 at 20, point_step 32; 3 rows of 4 points
    # plus 7 pad bytes per row. Points 1 and 6 are "no return" (0, 0, 0), point 9 has NaN y, point 10 inf z.
    n = 12
    v = xyz_values(n) | {"intensity": np.arange(n) * 10.0, "t": np.arange(n) * 1_000_000}
    v["x"][[1, 6]], v["y"][[1, 6]], v["z"][[1, 6]] = 0.0, -0.0, 0.0  # -0.0 is a zero too
    v["y"][9], v["z"][10] = np.nan, np.inf
    layout = XYZ + [("intensity", 16, "f4"), ("t", 20, "u4")]
    cloud = cloud_from_ros(make_cloud(layout, v, 32, height=3, row_pad=7), 991.5, "os_sensor", "/ouster/points")
    kept = [0, 2, 3, 4, 5, 7, 8, 11]
    expected = np.stack([v["x"], v["y"], v["z"]], axis=1)[kept].astype(np.float32)
    np.testing.assert_array_equal(cloud.xyz, expected)
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.flags.c_contiguous
    np.testing.assert_array_equal(cloud.intensity, np.array(kept, np.float32) * 10.0)
    np.testing.assert_allclose(cloud.time, np.array(kept) * 1e-3, rtol=0, atol=1e-15)  # 1 ms apart, uint32 ns
    assert (cloud.dropped_zero, cloud.dropped_nonfinite) == (2, 2)


def test_float64_xyz_and_values_beyond_float32_range_count_as_non_finite() -> None:
    layout = [("x", 0, "f8"), ("y", 8, "f8"), ("z", 16, "f8"), ("time", 24, "f8")]
    v = {"x": [1.25, 1e39, 3.0], "y": [-2.5, 0.0, 0.0], "z": [0.125, 0.0, 0.0], "time": [0.0, 0.01, 0.02]}
    cloud = cloud_from_ros(make_cloud(layout, {k: np.array(a) for k, a in v.items()}, 32), 5.0, "lidar")
    np.testing.assert_array_equal(cloud.xyz, np.array([[1.25, -2.5, 0.125], [3.0, 0.0, 0.0]], np.float32))
    np.testing.assert_array_equal(cloud.time, [0.0, 0.02])
    assert (cloud.dropped_zero, cloud.dropped_nonfinite) == (0, 1)  # 1e39 m overflows float32: inf


def test_big_endian_float64_organized_cloud_decodes_as_little_endian_does() -> None:
    layout = [("x", 0, "f8"), ("y", 8, "f8"), ("z", 16, "f8"), ("intensity", 24, "u2"), ("t", 28, "u4")]
    v = xyz_values(6) | {"intensity": np.arange(6), "t": np.arange(6) * 20_000_000}
    little = cloud_from_ros(make_cloud(layout, v, 40, height=2, row_pad=3), 50.0, "lidar")
    big = cloud_from_ros(make_cloud(layout, v, 40, height=2, row_pad=3, big=True), 50.0, "lidar")
    np.testing.assert_array_equal(big.xyz, np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float32))
    for a, b in ((little.xyz, big.xyz), (little.intensity, big.intensity), (little.time, big.time)):
        np.testing.assert_array_equal(a, b)
        assert b.dtype.isnative
    np.testing.assert_allclose(big.time, np.arange(6) * 0.02, atol=1e-15)


# (field, type, values, stamp, expected times s relative to the stamp, expected unit, expected relative)
TIME_CASES = [
    ("time", "f4", [0.0, 0.05, 0.099], 991.0, [0.0, 0.05, 0.099], "s", True),  # velodyne_pointcloud
    ("time", "f4", [-0.099, -0.05, 0.0], 991.0, [-0.099, -0.05, 0.0], "s", True),  # stamp at the sweep's end
    ("t", "u4", [0, 50_000_000, 99_900_000], 991.0, [0.0, 0.05, 0.0999], "ns", True),  # ouster-ros
    ("offset_time", "u4", [0, 1_000, 100_000_000], EPOCH, [0.0, 1e-6, 0.1], "ns", True),  # livox custom
    ("timestamp", "f8", [EPOCH, EPOCH + 0.05, EPOCH + 0.1], EPOCH, [0.0, 0.05, 0.1], "s", False),  # hesai
    ("timestamp", "f8", [991.0, 991.05, 991.1], 991.0, [0.0, 0.05, 0.1], "s", False),  # not "relative ms"
    ("timestamp", "f8", [EPOCH * 1e9, EPOCH * 1e9 + 5e7], EPOCH, [0.0, 0.05], "ns", False),  # livox driver2
    ("time_stamp", "f8", [EPOCH * 1e3, EPOCH * 1e3 + 50.0], EPOCH, [0.0, 0.05], "ms", False),
    ("time", "f4", [0.0, 50.0, 99.0], 991.0, [0.0, 0.05, 0.099], "ms", True),  # float ms
    ("time", "f8", [0.0, 50_000.0, 99_000.0], 0.5, [0.0, 0.05, 0.099], "us", True),  # float us, small stamp
]


@pytest.mark.parametrize("name, code, values, stamp, expected, unit, relative", TIME_CASES)
def test_time_field_unit_and_origin_are_detected(name, code, values, stamp, expected, unit, relative) -> None:
    n = len(values)
    layout = [*XYZ, (name, 16, code)]
    msg = make_cloud(layout, xyz_values(n) | {name: np.array(values, np.dtype(code))}, 24)
    decoded = decode_pointcloud2(msg, stamp, "lidar", "/points")
    assert decoded.time == TimeConvention(name, unit, relative, detected=True)
    # 3e-7 s: float32 holds 0.099 s to 4e-9 s and 99 ms to 4e-6 ms, float64 holds epoch seconds to 2.4e-7 s
    # and epoch nanoseconds to 256 ns; all far below what a sweep's motion makes of a point (~1e-3 s).
    np.testing.assert_allclose(decoded.cloud.time, expected, rtol=0, atol=3e-7)
    assert decoded.cloud.time.dtype == np.float64


def test_first_conventional_name_wins_and_overrides_are_obeyed() -> None:
    layout = [*XYZ, ("t", 12, "u4"), ("timestamp", 16, "f8"), ("ring", 24, "u2")]
    v = xyz_values(3) | {"t": [0, 50_000, 99_000], "timestamp": [EPOCH, EPOCH + 0.05, EPOCH + 0.099]}
    v |= {"ring": [0, 1, 2]}
    msg = make_cloud(layout, {k: np.asarray(a) for k, a in v.items()}, 32)
    assert decode_pointcloud2(msg, EPOCH, "l").time == TimeConvention("t", "ns", True, detected=True)  # "t" first
    # integer microseconds cannot be told from nanoseconds; the caller says so
    us = decode_pointcloud2(msg, EPOCH, "l", time_unit="us")
    assert us.time == TimeConvention("t", "us", True, detected=True)
    np.testing.assert_allclose(us.cloud.time, [0.0, 0.05, 0.099], atol=1e-12)
    other = decode_pointcloud2(msg, EPOCH, "l", time_field="timestamp")
    np.testing.assert_allclose(other.cloud.time, [0.0, 0.05, 0.099], atol=1e-6)
    given_ = decode_pointcloud2(msg, EPOCH, "l", time_field="ring", time_unit="ms", time_relative=True)
    assert given_.time == TimeConvention("ring", "ms", True, detected=False)
    np.testing.assert_array_equal(given_.cloud.time, [0.0, 0.001, 0.002])
    none = decode_pointcloud2(msg, EPOCH, "l", time_field="")
    assert none.time is None and none.cloud.time is None
    with pytest.raises(BadMessage, match=r"^PointCloud2 on /p: no time field 'stamp' \(fields: x, y, z, t, "):
        decode_pointcloud2(msg, EPOCH, "l", "/p", time_field="stamp")


def test_absolute_time_near_a_zero_stamp_needs_time_relative_false() -> None:
    # A simulator clock: stamp 0.2 s, absolute seconds 0.2 .. 0.3. Within 2 s of zero both readings fit, so the
    # detection says relative (times 0.2 .. 0.3 s after the stamp); time_relative=False reads them right.
    msg = make_cloud([*XYZ, ("time", 12, "f8")], xyz_values(2) | {"time": np.array([0.2, 0.3])}, 20)
    np.testing.assert_allclose(cloud_from_ros(msg, 0.2, "l").time, [0.2, 0.3])
    np.testing.assert_allclose(cloud_from_ros(msg, 0.2, "l", time_relative=False).time, [0.0, 0.1], atol=1e-15)


def _bad(msg) -> str:
    with pytest.raises(BadMessage) as info:
        cloud_from_ros(msg, 12.5, "lidar", "/points")
    text = str(info.value)
    assert "\n" not in text and text.startswith("PointCloud2 on /points: ") and text.endswith("(stamp 12.500000 s)")
    return text


def test_malformed_clouds_are_one_bad_message_line_naming_topic_and_field() -> None:
    layout = [*XYZ, ("t", 12, "u4")]
    ok = lambda: make_cloud(layout, xyz_values(4) | {"t": np.arange(4)}, 16, height=2, row_pad=2)  # noqa: E731
    msg = ok()
    msg.data = msg.data[:-1]
    assert "67 data bytes, expected 2 rows of 34 bytes" in _bad(msg)
    msg = ok()
    msg.point_step = 14
    assert "fields do not fit in point_step 14: 't' (1 x uint32 at offset 12) ends at byte 16" in _bad(msg)
    msg = ok()
    msg.fields[1].datatype = 9
    assert "field 'y' has unknown datatype 9" in _bad(msg)
    msg = ok()
    msg.fields[0].count = 0
    assert "field 'x' has count 0, expected 1" in _bad(msg)
    msg = ok()
    msg.fields[3].count = 0
    assert "field 't' has count 0, expected 1" in _bad(msg)
    msg = ok()
    msg.fields[2].datatype = 5
    assert "field 'z' is int32, expected float32 or float64" in _bad(msg)
    msg = ok()
    msg.row_step = 20
    assert "row_step 20 < width 2 * point_step 16" in _bad(msg)
    msg = ok()
    msg.width = -2
    assert "width -2 is negative" in _bad(msg)
    msg = ok()
    del msg.fields[1]
    assert "no 'y' field (fields: x, z, t)" in _bad(msg)


def test_huge_width_times_height_is_refused_without_allocating() -> None:
    msg = make_cloud([*XYZ], xyz_values(2), 12)
    msg.width, msg.height, msg.row_step = 2**40, 2**40, 12 * 2**40  # 1.2e12 points announced, 24 bytes given
    start = time.perf_counter()
    assert "24 data bytes, expected 1099511627776 rows of 13194139533312 bytes" in _bad(msg)
    assert time.perf_counter() - start < 0.5


def test_non_finite_or_unplaceable_times_are_refused() -> None:
    msg = make_cloud([*XYZ, ("time", 12, "f4")], xyz_values(3) | {"time": np.array([0.0, np.nan, 0.1])}, 16)
    assert "time field 'time' has 1 non-finite values" in _bad(msg)
    # float32 epoch seconds: 128 s resolution, no reading puts them within a 1 s sweep of the stamp
    msg = make_cloud([*XYZ, ("time", 12, "f4")], xyz_values(2) | {"time": np.array([EPOCH, EPOCH + 0.1])}, 16)
    text = _bad(msg)
    assert "time field 'time' (float32, " in text and "pass time_unit= and time_relative=" in text
    # a NaN time on a dropped point does not matter
    v = xyz_values(2) | {"time": np.array([0.0, np.nan])}
    v["x"][1] = np.nan
    cloud = cloud_from_ros(make_cloud([*XYZ, ("time", 12, "f4")], v, 16), 12.5, "lidar")
    assert len(cloud.xyz) == 1 and cloud.dropped_nonfinite == 1


def test_empty_cloud_decodes_to_no_points() -> None:
    msg = make_cloud([*XYZ, ("t", 12, "u4")], xyz_values(2) | {"t": np.arange(2)}, 16)
    msg.width, msg.row_step, msg.data = 0, 0, b""
    cloud = cloud_from_ros(msg, 1.0, "lidar")
    assert cloud.xyz.shape == (0, 3) and cloud.time.shape == (0,) and cloud.dropped_zero == 0


def test_real_ouster_os1_128_scans(shared_data) -> None:
    # ouster-ros layout, 128 x 1024 = 131,072 points, point_step 48, uint32 "t" ns from the stamp. The counts
    # are what this reader finds in the three recorded scans (no return written as (0, 0, 0)); none is NaN.
    expected = {  # stamp s -> (kept, dropped at (0, 0, 0))
        991.58736452: (107_647, 23_425),
        991.68731525: (107_357, 23_715),
        991.78732308: (107_532, 23_540),
    }
    with open_log(shared_data / "ouster-os1-128" / "scans.mcap") as reader:
        clouds = [message.msg for message in reader.messages(["/ouster/points"])]
    assert len(clouds) == 3
    for cloud in clouds:
        kept, zero = expected[min(expected, key=lambda s: abs(s - cloud.stamp))]
        assert (len(cloud.xyz), cloud.dropped_zero, cloud.dropped_nonfinite) == (kept, zero, 0)
        assert kept + zero == 128 * 1024 and cloud.frame_id == "os_sensor"
        r = np.linalg.norm(cloud.xyz, axis=1)
        assert r.min() > 1.0 and r.max() < 300.0  # m: beyond the OS1's blind zone, within its range
        # one 10 Hz sweep: times from the stamp's column (0 s) to the last column, 1023/1024 * 0.1 s later
        assert cloud.time.min() == 0.0 and 0.0995 < cloud.time.max() < 0.1
        assert len(np.unique(cloud.time)) > 1000  # one time per column, not per scan


# -- property test: whatever the layout, a cloud of finite non-zero points or BadMessage ---------------------

NAMES = ["x", "y", "z", "intensity", "t", "time", "timestamp", "offset_time", "ring", ""]
SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}


@st.composite
def clouds(draw):
    """Mostly plausible layouts (so that many decode), each part sometimes broken."""
    names = ["x", "y", "z"] if draw(st.integers(0, 9)) else []
    names += draw(st.lists(st.sampled_from(NAMES), max_size=4))
    fields, end = [], 0
    for name in draw(st.permutations(names)):
        if not draw(st.integers(0, 29)):
            datatype = draw(st.sampled_from([0, 9, 255]))  # unknown
        elif name in ("x", "y", "z"):
            datatype = draw(st.sampled_from([7, 8, 7, 8, 7, 8, 5]))
        else:
            datatype = draw(st.integers(1, 8))
        offset = end + draw(st.sampled_from([0, 0, 1, 4])) if draw(st.integers(0, 19)) else draw(st.integers(0, 40))
        count = draw(st.sampled_from([0, 2])) if not draw(st.integers(0, 29)) else 1
        fields.append(SimpleNamespace(name=name, offset=offset, datatype=datatype, count=count))
        end = max(end, offset + count * SIZES.get(datatype, 1))
    point_step = end + draw(st.integers(0, 6)) if draw(st.integers(0, 19)) else draw(st.integers(0, 48))
    height, width = draw(st.integers(1, 4)), draw(st.integers(1, 6))
    if not draw(st.integers(0, 19)):
        height, width = draw(st.sampled_from([(0, 3), (2, 0), (2**31, 2**31)]))  # empty, or 4.6e18 points
    row_step = width * point_step + draw(st.integers(0, 5)) if draw(st.integers(0, 19)) else draw(st.integers(0, 300))
    size = height * row_step if draw(st.integers(0, 9)) else draw(st.integers(0, 1200))
    size = min(size, 1200)
    if draw(st.booleans()):  # hypothesis' bytes: many zeros, special patterns
        data = draw(st.binary(min_size=size, max_size=size))
    else:  # uniform bytes: mostly finite non-zero floats of any magnitude
        data = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).integers(0, 256, size, np.uint8).tobytes()
    return SimpleNamespace(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=draw(st.booleans()),
        point_step=point_step,
        row_step=row_step,
        data=data,
        is_dense=False,
    )


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=clouds(), stamp=st.sampled_from([0.0, 991.5, EPOCH]))
def test_any_layout_gives_finite_nonzero_points_or_bad_message(msg, stamp) -> None:
    try:
        decoded = decode_pointcloud2(msg, stamp, "lidar", "/fuzz")
    except BadMessage as exc:
        assert str(exc).startswith("PointCloud2 on /fuzz: ") and "\n" not in str(exc)
        return
    cloud = decoded.cloud
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.ndim == 2 and cloud.xyz.shape[1] == 3
    assert np.isfinite(cloud.xyz).all() and (cloud.xyz != 0).any(axis=1).all()
    assert len(cloud.xyz) + cloud.dropped_zero + cloud.dropped_nonfinite == msg.height * msg.width
    if cloud.time is not None:
        assert cloud.time.shape == (len(cloud.xyz),) and np.isfinite(cloud.time).all()
    if cloud.intensity is not None:
        assert cloud.intensity.shape == (len(cloud.xyz),)


def test_the_numba_kernel_keeps_numpys_points_values_and_counts() -> None:
    # pointcloud2_numba reads '<f4' x y z at 4-byte offsets from the blob's float32 view: the same kept points in
    # order, the same float32 values (-0.0 too), intensity and times gathered at them, the same dropped counts, as
    # numpy's structured view, on an organized cloud with point and row padding, NaN, inf and zero points.
    pytest.importorskip("numba")
    import importlib

    module = importlib.import_module("prism_loc.io.pointcloud2")
    rng = np.random.default_rng(4)
    n = 6 * 50
    values = {axis: rng.normal(0, 20, n).astype(np.float32) for axis in "xyz"}
    values["x"][:7], values["y"][10:13], values["z"][20:22] = np.nan, np.inf, -np.inf
    for axis in "xyz":
        values[axis][30:40] = 0.0
    values["x"][40], values["y"][41] = -0.0, -0.0  # a (-0, 0, 0) point is a zero point; (-0, y, z) is kept
    values["y"][40] = values["z"][40] = 0.0
    values["intensity"] = rng.uniform(0, 255, n).astype(np.float32)
    values["t"] = np.tile(np.linspace(0, 0.1, 50), 6)
    layout = [("x", 0, "f4"), ("y", 4, "f4"), ("z", 8, "f4"), ("intensity", 16, "f4"), ("t", 20, "f8")]
    cloud = make_cloud(layout, values, point_step=32, height=6, row_pad=8)
    fast = decode_pointcloud2(cloud, 5.0, "lidar", "/points").cloud
    previous = module.use_numba(False)
    try:
        slow = decode_pointcloud2(cloud, 5.0, "lidar", "/points").cloud
    finally:
        module.use_numba(previous)
    assert np.array_equal(fast.xyz, slow.xyz) and np.array_equal(np.signbit(fast.xyz), np.signbit(slow.xyz))
    assert fast.xyz.dtype == np.float32 and fast.xyz.flags.c_contiguous
    assert np.array_equal(fast.intensity, slow.intensity) and np.array_equal(fast.time, slow.time)
    assert (fast.dropped_zero, fast.dropped_nonfinite) == (slow.dropped_zero, slow.dropped_nonfinite) == (11, 12)
    assert len(fast.xyz) == n - 23 and fast.xyz[41 - 23, 1] == 0.0 and np.signbit(fast.xyz[41 - 23, 1])  # point 41

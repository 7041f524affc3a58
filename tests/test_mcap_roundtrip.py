"""Ros2McapWriter -> our reader and rosbags' AnyReader: every message type comes back identical;
PointCloud2 layouts drivers really use (padding, big endian, row padding, time conventions, NaN points)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from prism_loc import messages as m
from prism_loc.errors import UserError
from prism_loc.io.log_base import seconds
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.ros_convert import from_ros
from prism_loc.io.ros_dicts import stamp_to_ros, to_ros_dict

T0 = 1_700_000_000.0  # s, a realistic epoch stamp (float64 resolution there is 0.24 us)


def _cov(n: int, seed: int) -> np.ndarray:
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T


def sample_messages() -> list[tuple[str, object]]:
    """One message of every supported type, with non-trivial values in every field."""
    rng = np.random.default_rng(7)
    ranges = rng.uniform(0.1, 12.0, 720).astype(np.float32)
    ranges[[3, 50]] = np.nan
    ranges[100] = np.inf
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    return [
        (
            "/scan",
            m.LaserScan(
                T0 + 0.125,
                "laser",
                -3.125,
                3.125,
                0.0087,
                1.5e-4,
                0.1,
                0.12,
                12.0,
                ranges,
                rng.random(720).astype(np.float32),
            ),
        ),
        (
            "/points",
            m.PointCloud(
                T0 + 0.2,
                "velodyne",
                rng.normal(size=(50, 3)).astype(np.float32),
                rng.random(50).astype(np.float32),
                np.linspace(0.0, 0.099, 50),
            ),
        ),
        (
            "/imu",
            m.Imu(
                T0 + 0.01,
                "imu_link",
                q,
                np.array([0.01, -0.02, 0.3]),
                np.array([0.1, 9.81, 0.2]),
                _cov(3, 1),
                _cov(3, 2),
                _cov(3, 3),
            ),
        ),
        ("/fix", m.NavSatFix(T0 + 0.4, "gps", 42.375812, -71.147394666, 7.3, 1, 1, np.diag([0.81, 0.81, 3.24]), 1)),
        (
            "/odom",
            m.Odometry(
                T0 + 0.05,
                "odom",
                "base_link",
                np.array([1.5, -2.25, 0.0]),
                q,
                _cov(6, 4),
                np.array([0.5, 0.0, 0.0]),
                np.array([0.0, 0.0, -0.25]),
                _cov(6, 5),
            ),
        ),
        (
            "/tf",
            m.TFMessage(
                [
                    m.Transform(T0 + 0.05, "odom", "base_link", np.array([1.5, -2.25, 0.0]), q),
                    m.Transform(T0 + 0.06, "map", "odom", np.array([0.1, 0.2, 0.0]), np.array([0.0, 0.0, 0.0, 1.0])),
                ],
                static=False,
            ),
        ),
        (
            "/tf_static",
            m.TFMessage(
                [
                    m.Transform(
                        T0,
                        "base_link",
                        "laser",
                        np.array([0.1, 0.0, 0.2]),
                        np.array([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]),
                    )
                ],
                static=True,
            ),
        ),
        ("/ground_truth", m.PoseStamped(T0 + 0.3, "map", np.array([3.0, 4.0, 0.0]), q)),
        ("/initialpose", m.PoseWithCovarianceStamped(T0 + 0.35, "map", np.array([3.0, 4.0, 0.0]), q, _cov(6, 6))),
        (
            "/map",
            m.OccupancyGridMsg(
                T0,
                "map",
                0.05,
                4,
                3,
                np.array([-1.0, -2.0, 0.0]),
                np.array([0.0, 0.0, 0.0, 1.0]),
                np.array([[0, 100, -1, 50], [0, 0, 0, 0], [100, 100, -1, -1]], dtype=np.int8),
            ),
        ),
        ("/cmd_vel", m.Twist(T0 + 0.45, np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))),
    ]


def assert_same(a: object, b: object, path: str = "msg") -> None:
    """Field by field: arrays identical (NaN where NaN), stamps to the nanosecond, the rest equal."""
    assert type(a) is type(b), path
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{path}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif path.endswith("stamp"):
        assert abs(a - b) < 1e-9, f"{path}: {a} vs {b}"
    elif isinstance(a, float):
        # float32 fields of the message (LaserScan angles, ranges limits) come back as the float32 value.
        assert a == b or np.float32(a) == np.float32(b), f"{path}: {a} vs {b}"
    else:
        assert a == b, f"{path}: {a!r} vs {b!r}"


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[str, object]]]:
    path = tmp_path_factory.mktemp("rt") / "all.mcap"
    samples = sample_messages()
    with Ros2McapWriter(path) as writer:
        for topic, msg in samples:
            writer.write(topic, msg)
    return path, samples


def test_every_type_round_trips_through_our_reader(written) -> None:
    path, samples = written
    with open_log(path) as reader:
        got = {message.topic: message for message in reader.messages()}
        assert reader.unsupported_topics == {}
    assert sorted(got) == sorted(topic for topic, _ in samples)
    for topic, msg in samples:
        assert got[topic].ros_type == {v: k for k, v in m.ROS_TYPES.items()}[type(msg)]
        assert_same(msg, got[topic].msg, topic)


def test_every_type_reads_back_with_rosbags_anyreader(written) -> None:
    path, samples = written
    expected = dict(samples)
    with AnyReader([path]) as reader:
        seen = {}
        for connection, log_ns, raw in reader.messages():
            obj = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] = from_ros(connection.msgtype, obj, topic=connection.topic, log_time=seconds(log_ns))
            if connection.topic == "/scan":  # the raw rosbags object too, not only through from_ros
                np.testing.assert_array_equal(obj.ranges, expected["/scan"].ranges)
                assert (obj.header.stamp.sec, obj.header.stamp.nanosec) == (1_700_000_000, 125_000_000)
            if connection.topic == "/map":
                assert obj.info.width == 4 and obj.info.height == 3 and list(obj.data[:4]) == [0, 100, -1, 50]
    for topic, msg in samples:
        assert_same(msg, seen[topic], topic)


def test_file_is_written_like_ros2_bag_record(written) -> None:
    path, samples = written
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary.statistics.message_count == len(samples)
    assert summary.chunk_indexes, "chunk indexes are what seeking uses"
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        assert schema.data.decode() == typestore.generate_msgdef(schema.name, ros_version=2)[0]
        qos = channel.metadata["offered_qos_profiles"]
        latched = channel.topic in ("/tf_static", "/map")
        assert ("durability: 1\n" in qos) == latched and ("durability: 2\n" in qos) != latched, channel.topic
    # The LaserScan definition ends with its dependencies, as ros2 bag record writes it.
    scan_schema = next(s for s in summary.schemas.values() if s.name == "sensor_msgs/msg/LaserScan").data.decode()
    assert scan_schema.startswith("std_msgs/Header header\nfloat32 angle_min\n")
    assert "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n" in scan_schema


def test_log_time_defaults_to_stamp_and_tf_uses_first_transform(written) -> None:
    path, samples = written
    with open_log(path) as reader:
        times = {message.topic: message.log_time for message in reader.messages()}
        assert reader.index.start == pytest.approx(T0, abs=1e-6)
        assert reader.index.end == pytest.approx(T0 + 0.45, abs=1e-6)  # the Twist, latest stamp
    assert times["/tf"] == pytest.approx(T0 + 0.05, abs=1e-6)
    assert times["/scan"] == pytest.approx(T0 + 0.125, abs=1e-6)


def test_stamp_split_into_sec_and_nanosec_carries() -> None:
    assert stamp_to_ros(12.25) == {"sec": 12, "nanosec": 250_000_000}
    assert stamp_to_ros(12.9999999999) == {"sec": 13, "nanosec": 0}  # rounds up to a whole second
    assert stamp_to_ros(-0.5) == {"sec": -1, "nanosec": 500_000_000}


def _pointfield(name: str, offset: int, datatype: int) -> SimpleNamespace:
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=1)


def _cloud_msg(points: np.ndarray, fields, point_step: int, height: int = 1, row_pad: int = 0, big: bool = False):
    """A PointCloud2-like object from a structured array (rows of `width` points, `row_pad` bytes per row)."""
    width = len(points) // height
    rows = points.view(np.uint8).reshape(height, width * point_step)
    data = np.concatenate([rows, np.full((height, row_pad), 0xAB, np.uint8)], axis=1).tobytes()
    header = SimpleNamespace(stamp=SimpleNamespace(sec=100, nanosec=500_000_000), frame_id="lidar")
    return SimpleNamespace(
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big,
        point_step=point_step,
        row_step=width * point_step + row_pad,
        data=data,
        is_dense=False,
    )


def test_pointcloud2_velodyne_layout_with_padding_and_nan_points() -> None:
    # velodyne_pointcloud: x y z f4 at 0, 4, 8, 4 pad bytes, intensity f4 at 16, ring u2 at 20, time f4 at 22;
    # point_step 32 leaves 6 trailing pad bytes. Point 1 has NaN x and must be dropped with its fields.
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "ring", "time"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
            "offsets": [0, 4, 8, 16, 20, 22],
            "itemsize": 32,
        }
    )
    pts = np.zeros(4, dtype)
    pts["x"], pts["y"], pts["z"] = [1.0, np.nan, 3.0, 4.0], [0.5, 0.5, -0.5, 2.0], [0.1, 0.2, 0.3, 0.4]
    pts["intensity"], pts["ring"], pts["time"] = [10, 20, 30, 40], [0, 1, 2, 3], [0.0, 0.025, 0.05, 0.075]
    fields = [
        _pointfield("x", 0, 7),
        _pointfield("y", 4, 7),
        _pointfield("z", 8, 7),
        _pointfield("intensity", 16, 7),
        _pointfield("ring", 20, 4),
        _pointfield("time", 22, 7),
    ]
    cloud = from_ros("sensor_msgs/msg/PointCloud2", _cloud_msg(pts, fields, 32, height=2, row_pad=5), topic="/points")
    assert cloud.stamp == 100.5 and cloud.frame_id == "lidar"
    np.testing.assert_array_equal(cloud.xyz, np.array([[1.0, 0.5, 0.1], [3.0, -0.5, 0.3], [4.0, 2.0, 0.4]], np.float32))
    np.testing.assert_array_equal(cloud.intensity, np.array([10, 30, 40], np.float32))
    np.testing.assert_allclose(cloud.time, [0.0, 0.05, 0.075], atol=1e-8)  # float32 seconds relative to the stamp


def test_pointcloud2_big_endian_ouster_nanosecond_time() -> None:
    # ouster-ros: "t" is uint32 nanoseconds since the stamp; here big endian to check is_bigendian is honoured.
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "t"],
            "formats": [">f4", ">f4", ">f4", ">u4"],
            "offsets": [0, 4, 8, 12],
            "itemsize": 16,
        }
    )
    pts = np.zeros(2, dtype)
    pts["x"], pts["y"], pts["z"], pts["t"] = [1.5, -2.0], [0.25, 8.0], [0.0, 1.0], [0, 50_000_000]
    fields = [_pointfield("x", 0, 7), _pointfield("y", 4, 7), _pointfield("z", 8, 7), _pointfield("t", 12, 6)]
    cloud = from_ros("sensor_msgs/msg/PointCloud2", _cloud_msg(pts, fields, 16, big=True))
    np.testing.assert_array_equal(cloud.xyz, np.array([[1.5, 0.25, 0.0], [-2.0, 8.0, 1.0]], np.float32))
    np.testing.assert_allclose(cloud.time, [0.0, 0.05], atol=1e-12)
    assert cloud.intensity is None


def test_pointcloud2_absolute_timestamp_field_is_made_relative() -> None:
    # hesai / robosense: "timestamp" float64 absolute seconds; the stamp is 100.5 s, the points 100.5 and 100.6 s.
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("timestamp", "<f8")])
    pts = np.zeros(2, dtype)
    pts["x"], pts["timestamp"] = [1.0, 2.0], [1_600_000_100.5, 1_600_000_100.6]
    fields = [_pointfield("x", 0, 7), _pointfield("y", 4, 7), _pointfield("z", 8, 7), _pointfield("timestamp", 12, 8)]
    msg = _cloud_msg(pts, fields, 20)
    msg.header.stamp = SimpleNamespace(sec=1_600_000_100, nanosec=500_000_000)
    cloud = from_ros("sensor_msgs/msg/PointCloud2", msg)
    np.testing.assert_allclose(cloud.time, [0.0, 0.1], atol=1e-6)


def test_pointcloud_writer_layout_is_packed_xyz_intensity_time() -> None:
    cloud = m.PointCloud(5.0, "lidar", np.ones((3, 3), np.float32), np.zeros(3, np.float32), np.zeros(3))
    d = to_ros_dict(cloud)
    assert [(f["name"], f["offset"], f["datatype"]) for f in d["fields"]] == [
        ("x", 0, 7),
        ("y", 4, 7),
        ("z", 8, 7),
        ("intensity", 12, 7),
        ("time", 16, 8),
    ]
    assert d["point_step"] == 24 and d["row_step"] == 72 and d["data"].size == 72


def test_pointcloud2_inconsistent_layouts_name_the_topic() -> None:
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    pts = np.zeros(2, dtype)
    fields = [_pointfield("x", 0, 7), _pointfield("y", 4, 7), _pointfield("z", 8, 7)]
    msg = _cloud_msg(pts, fields, 12)
    msg.point_step = 8  # z at offset 8 cannot fit in an 8-byte point
    with pytest.raises(UserError, match=r"PointCloud2 on /points: fields do not fit in point_step 8"):
        from_ros("sensor_msgs/msg/PointCloud2", msg, topic="/points")
    msg = _cloud_msg(pts, fields[:2], 12)
    with pytest.raises(UserError, match=r"PointCloud2 on /points: no 'z' field \(fields: x, y\)"):
        from_ros("sensor_msgs/msg/PointCloud2", msg, topic="/points")
    msg = _cloud_msg(pts, fields, 12)
    msg.data = msg.data[:20]
    with pytest.raises(UserError, match=r"PointCloud2 on /points: 20 data bytes, expected 1 rows of 24 bytes"):
        from_ros("sensor_msgs/msg/PointCloud2", msg, topic="/points")


def test_same_messages_give_the_same_bytes(tmp_path: Path) -> None:
    # The simulator's seeded determinism is checked by hashing its MCAP: the writer adds no wall-clock time.
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for path in paths:
        with Ros2McapWriter(path) as writer:
            for topic, msg in sample_messages():
                writer.write(topic, msg)
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_the_io_package_never_imports_the_gui() -> None:
    import subprocess
    import sys

    code = (
        "import sys, prism_loc.io.log_reader, prism_loc.io.replay, prism_loc.io.mcap_writer, "
        "prism_loc.io.mcap_source, prism_loc.io.rosbags_source; print('viser' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

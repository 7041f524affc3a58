"""open_log on real recordings (ROS 2 MCAP, rosbag2 sqlite without definitions, ROS 1 bag) and on
hand-made files: index from the summary alone, seeking by the chunk index, find_topic, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer
from rosbags.typesys import Stores, get_typestore

from prism_loc import messages as m
from prism_loc.errors import UserError
from prism_loc.geometry import yaw_from_quaternion
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter, qos_profile_yaml
from prism_loc.io.ros_dicts import stamp_to_ros, to_ros_dict

OLIN_COUNTS = {"/odom": 920, "/tf": 953, "/scan": 357, "/cmd_vel": 192, "/tf_static": 2, "/robot_description": 1}
CHUNK_RECORDS_OFFSET = 53  # bytes from a Chunk record's opcode to its records: 1+8 opcode/length, 3x8 times/size, 4 crc, 4+4 "zstd", 8 length


def _scan(stamp: float, beams: int = 720, seed: int = 0) -> m.LaserScan:
    ranges = np.random.default_rng(seed).uniform(0.2, 10.0, beams).astype(np.float32)
    return m.LaserScan(stamp, "laser", -np.pi, np.pi, 2 * np.pi / beams, 0.0, 0.1, 0.12, 12.0, ranges, ranges.copy())


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1000 scans at 10 Hz from t = 50 s: 5.8 MB of float32, so several 1 MB chunks."""
    path = tmp_path_factory.mktemp("long") / "long.mcap"
    with Ros2McapWriter(path) as writer:
        for i in range(1000):
            writer.write("/scan", _scan(50.0 + 0.1 * i, seed=i))
            if i % 2 == 0:
                writer.write(
                    "/odom",
                    m.Odometry(
                        50.0 + 0.1 * i,
                        "odom",
                        "base_link",
                        np.zeros(3),
                        np.array([0, 0, 0, 1.0]),
                        np.zeros((6, 6)),
                        np.zeros(3),
                        np.zeros(3),
                        np.zeros((6, 6)),
                    ),
                )
    return path


def test_olin_mcap_index_topics_and_first_scan(shared_data: Path) -> None:
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        index = reader.index
        assert index.format == "mcap" and index.notes == []
        assert {name: info.count for name, info in index.topics.items()} == OLIN_COUNTS
        assert index.topics["/scan"].ros_type == "sensor_msgs/msg/LaserScan"
        # Statistics: message_start_time 1663967375548411329 ns, message_end_time 1663967421750980061 ns.
        assert index.start == pytest.approx(1663967375.548411329, abs=1e-6)
        assert index.duration == pytest.approx(46.202568732, abs=1e-6)
        assert reader.unsupported_topics == {"/robot_description": 1}  # std_msgs/msg/String
        scan = next(reader.messages(["/scan"])).msg
    assert len(scan.ranges) == 720 and scan.ranges.dtype == np.float32
    assert int((~np.isfinite(scan.ranges)).sum()) == 175
    assert scan.frame_id == "rplidar_link" and scan.range_max == 12.0


def test_olin_static_transforms_carry_the_lidar_mount(shared_data: Path) -> None:
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        static = reader.static_transforms()
    mount = [t for t in static if t.child_frame_id == "rplidar_link"]
    assert len(static) == 56 and len(mount) == 1 and mount[0].frame_id == "base_link"
    assert yaw_from_quaternion(mount[0].rotation) == pytest.approx(1.5708, abs=1e-3)  # README: yaw +1.571 rad


def test_sqlite_bag_decodes_with_humble_types_like_the_mcap(shared_data: Path) -> None:
    folder = shared_data / "olin-mac-turtlebot4/rosbag2-sqlite"
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        mcap_scans = [x.msg for x in reader.messages(["/scan"], end=reader.index.start + 2.0)]
    for path, fmt in ((folder, "rosbag2-sqlite3"), (folder / "macfirst_floor_take_2_0.db3", "sqlite3")):
        with open_log(path) as reader:
            assert reader.index.format == fmt
            assert {name: info.count for name, info in reader.index.topics.items()} == OLIN_COUNTS
            assert reader.index.end == pytest.approx(1663967421.750980061, abs=1e-6)
            scans = [x.msg for x in reader.messages(["/scan"], end=reader.index.start + 2.0)]
        assert len(scans) == len(mcap_scans) > 10
        np.testing.assert_array_equal(scans[0].ranges, mcap_scans[0].ranges)
        assert scans[-1].stamp == mcap_scans[-1].stamp


def test_ros1_bag_navsatfix_and_the_mcap_conversion_agree(shared_data: Path) -> None:
    bags = shared_data / "robot-localization-bags"
    with open_log(bags / "test1.bag") as reader:
        assert reader.index.format == "ros1-bag"
        assert reader.find_topic("sensor_msgs/NavSatFix") == "/fix"  # ROS 1 spelling accepted
        fixes = [x.msg for x in reader.messages(["/fix"])]
    assert len(fixes) == 989
    assert {f.status for f in fixes} == {1} and {f.position_covariance_type for f in fixes} == {1}  # README
    with open_log(bags / "husky_test1.mcap") as reader:
        assert reader.index.topics["/fix"].count == 989
        first = next(reader.messages(["/fix"])).msg
    assert (first.latitude, first.longitude, first.stamp) == (fixes[0].latitude, fixes[0].longitude, fixes[0].stamp)
    np.testing.assert_array_equal(first.position_covariance, np.diag([0.81, 0.81, 3.24]))


def test_index_comes_from_the_summary_without_reading_data(long_log: Path, tmp_path: Path) -> None:
    # Wreck the first chunk's records: the index must not notice (it reads only the summary), decoding must.
    broken = tmp_path / "broken.mcap"
    data = bytearray(long_log.read_bytes())
    with open(long_log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    first = chunks[0].chunk_start_offset + CHUNK_RECORDS_OFFSET
    data[first : first + 64] = bytes(64)
    broken.write_bytes(bytes(data))
    with open_log(broken) as reader:
        assert {n: i.count for n, i in reader.index.topics.items()} == {"/scan": 1000, "/odom": 500}
        assert reader.index.start == pytest.approx(50.0) and reader.index.end == pytest.approx(149.9)
        with pytest.raises(UserError, match=r"broken\.mcap: corrupt MCAP data"):
            list(reader.messages(["/scan"]))
        # Seeking past the wrecked chunk works: start uses the chunk index, not a scan from the beginning.
        t = chunks[-1].message_start_time * 1e-9 + 0.05
        late = [x.msg.stamp for x in reader.messages(["/scan"], start=t)]
    assert late[0] == pytest.approx(np.ceil((t - 50.0) / 0.1) * 0.1 + 50.0) and late[-1] == pytest.approx(149.9)


def test_start_and_end_select_log_times(long_log: Path) -> None:
    with open_log(long_log) as reader:
        stamps = [x.log_time for x in reader.messages(["/scan"], start=60.0, end=61.0)]
        assert stamps == pytest.approx([60.0 + 0.1 * k for k in range(10)])  # start inclusive, end exclusive
        both = list(reader.messages(None, start=60.0, end=60.25))
    assert [(x.topic, round(x.log_time, 3)) for x in both] == [
        ("/scan", 60.0),
        ("/odom", 60.0),
        ("/scan", 60.1),
        ("/scan", 60.2),
        ("/odom", 60.2),
    ]


def test_mcap_without_summary_is_indexed_by_scanning(tmp_path: Path) -> None:
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "nosummary.mcap"
    from prism_loc.io.mcap_writer import _MessageBuilder

    builder = _MessageBuilder(typestore)
    with open(path, "wb") as f:
        writer = Writer(
            f,
            index_types=IndexType.NONE,
            use_statistics=False,
            use_summary_offsets=False,
            repeat_channels=False,
            repeat_schemas=False,
            use_chunking=False,
        )
        writer.start(profile="ros2")
        schema = writer.register_schema(
            "sensor_msgs/msg/LaserScan",
            "ros2msg",
            typestore.generate_msgdef("sensor_msgs/msg/LaserScan", ros_version=2)[0].encode(),
        )
        channel = writer.register_channel("/scan", "cdr", schema, {"offered_qos_profiles": qos_profile_yaml("/scan")})
        for i in range(5):
            scan = _scan(10.0 + i, beams=8)
            raw = typestore.serialize_cdr(
                builder.build("sensor_msgs/msg/LaserScan", to_ros_dict(scan)), "sensor_msgs/msg/LaserScan"
            )
            ns = stamp_to_ros(scan.stamp)["sec"] * 1_000_000_000
            writer.add_message(channel, ns, bytes(raw), ns)
        writer.finish()
    with open_log(path) as reader:
        assert reader.index.topics["/scan"].count == 5
        assert (reader.index.start, reader.index.end) == (10.0, 14.0)
        assert "scanning" in reader.index.notes[0]
        assert [x.msg.stamp for x in reader.messages(start=12.0)] == [12.0, 13.0, 14.0]


def test_find_topic_prefers_conventional_names_and_checks_types(tmp_path: Path) -> None:
    path = tmp_path / "topics.mcap"
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    with Ros2McapWriter(path) as writer:
        writer.write("/front/scan_raw", _scan(1.0, beams=4))
        writer.write("/scan", _scan(1.0, beams=4))
        writer.write(
            "/odom_raw",
            m.Odometry(1.0, "odom", "base", np.zeros(3), identity, np.eye(6), np.zeros(3), np.zeros(3), np.eye(6)),
        )
        writer.write("/tf_static", m.TFMessage([m.Transform(1.0, "a", "b", np.zeros(3), identity)], static=True))
        writer.write("/tf", m.TFMessage([m.Transform(1.0, "odom", "base", np.zeros(3), identity)], static=False))
    with open_log(path) as reader:
        assert reader.find_topic("sensor_msgs/msg/LaserScan") == "/scan"
        assert reader.find_topic("nav_msgs/msg/Odometry") == "/odom_raw"  # the only one
        assert reader.find_topic("tf2_msgs/msg/TFMessage") == "/tf"
        assert reader.find_topic("sensor_msgs/msg/Imu") is None
        assert reader.find_topic("sensor_msgs/msg/LaserScan", "/front/scan_raw") == "/front/scan_raw"
        with pytest.raises(
            UserError, match=r"topic /odom_raw is nav_msgs/msg/Odometry, expected sensor_msgs/msg/LaserScan$"
        ):
            reader.find_topic("sensor_msgs/msg/LaserScan", "/odom_raw")
        with pytest.raises(
            UserError, match=r"topics\.mcap: no topic /imu in this log \(topics: /front/scan_raw, /odom_raw"
        ):
            reader.find_topic("sensor_msgs/msg/Imu", "/imu")
        assert [t.child_frame_id for t in reader.static_transforms()] == ["b"]


def test_asking_for_an_unsupported_topic_names_it(shared_data: Path) -> None:
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        with pytest.raises(
            UserError, match=r"topic /robot_description has type std_msgs/msg/String, which prism_loc cannot read"
        ):
            next(reader.messages(["/scan", "/robot_description"]))
        topics = {x.topic for x in reader.messages(end=reader.index.start + 1.0)}
    assert "/robot_description" not in topics and {"/scan", "/tf_static"} <= topics


def test_bad_files_are_one_line_user_errors(tmp_path: Path, long_log: Path) -> None:
    with pytest.raises(UserError, match=r"missing\.mcap: no such log file or folder"):
        open_log(tmp_path / "missing.mcap")
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a log\n")
    with pytest.raises(UserError, match=r"notes\.mcap: not an MCAP file"):
        open_log(text)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(long_log.read_bytes()[:1_500_000])
    with pytest.raises(UserError, match=r"cut\.mcap: truncated MCAP file") as error:
        open_log(cut)
    assert "\n" not in str(error.value)
    with pytest.raises(UserError, match=r"unknown log format \.txt"):
        (tmp_path / "a.txt").write_text("x")
        open_log(tmp_path / "a.txt")
    with pytest.raises(UserError, match=r"rosbag2 folder with a metadata\.yaml"):
        open_log(tmp_path)


def test_bad_bags_name_the_file(tmp_path: Path, shared_data: Path) -> None:
    text = tmp_path / "x.bag"
    text.write_text("hello\n")
    with pytest.raises(UserError, match=r"x\.bag: cannot read this ros1-bag log \(File magic is invalid"):
        open_log(text)
    cut = tmp_path / "cut.bag"
    cut.write_bytes((shared_data / "robot-localization-bags/test1.bag").read_bytes()[:300_000])
    with pytest.raises(UserError, match=r"cut\.bag: cannot read this ros1-bag log"):
        open_log(cut)
    db = tmp_path / "x.db3"
    db.write_text("hello\n")
    with pytest.raises(UserError, match=r"x\.db3: cannot read this sqlite3 log .*not a database"):
        open_log(db)


def test_rosbag2_folder_with_one_mcap_reads_the_mcap_directly(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    folder.mkdir()
    with Ros2McapWriter(folder / "bag_0.mcap") as writer:
        for k in range(3):
            writer.write("/scan", _scan(5.0 + k, beams=4))
    metadata = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - bag_0.mcap\n"
    (folder / "metadata.yaml").write_text(metadata)
    for path in (folder, folder / "metadata.yaml"):
        with open_log(path) as reader:
            assert reader.index.format == "rosbag2-mcap" and reader.index.topics["/scan"].count == 3
            assert [x.msg.stamp for x in reader.messages("/scan", start=6.0)] == [6.0, 7.0]
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: leveldb\n")
    with pytest.raises(UserError, match=r"metadata\.yaml: storage_identifier 'leveldb', expected sqlite3 or mcap"):
        open_log(folder)


def test_ros1_bag_written_with_noetic_types_reads_through_the_same_converters(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Ros1Writer

    from prism_loc.io.mcap_writer import _MessageBuilder

    typestore = get_typestore(Stores.ROS1_NOETIC)
    builder = _MessageBuilder(typestore)
    scan = _scan(1_400_000_000.5, beams=16, seed=4)
    fields = to_ros_dict(scan)
    fields["header"]["seq"] = 7  # ROS 1 headers carry a sequence number
    path = tmp_path / "ros1.bag"
    with Ros1Writer(path) as writer:
        connection = writer.add_connection("/base_scan", "sensor_msgs/msg/LaserScan", typestore=typestore)
        raw = typestore.serialize_ros1(builder.build("sensor_msgs/msg/LaserScan", fields), "sensor_msgs/msg/LaserScan")
        writer.write(connection, 1_400_000_000_600_000_000, raw)
    with open_log(path) as reader:
        assert reader.index.topics["/base_scan"].ros_type == "sensor_msgs/msg/LaserScan"
        assert reader.find_topic("sensor_msgs/LaserScan") == "/base_scan"
        (message,) = list(reader.messages())
    assert message.log_time == pytest.approx(1_400_000_000.6, abs=1e-6)
    assert message.msg.stamp == pytest.approx(scan.stamp, abs=1e-6)
    np.testing.assert_array_equal(message.msg.ranges, scan.ranges)


def test_two_live_iterators_on_one_reader_do_not_disturb_each_other(long_log: Path) -> None:
    # The app reads a map or static TF while a replay is suspended mid-file; each chunk read seeks first.
    with open_log(long_log) as reader:
        scans = [x.log_time for x in reader.messages(["/scan"])]
        odoms = [x.log_time for x in reader.messages(["/odom"], start=120.0)]
        a, b = reader.messages(["/scan"]), reader.messages(["/odom"], start=120.0)
        mixed_a, mixed_b = [], []
        for item in a:
            mixed_a.append(item.log_time)
            other = next(b, None)
            if other is not None:
                mixed_b.append(other.log_time)
    assert mixed_a == scans and mixed_b == odoms and len(odoms) == 150

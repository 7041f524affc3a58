"""Bad logs: a broken file is one UserError line naming it; one bad message in a good log is skipped and
counted (LogReader.skipped / skip_reasons / skipped_summary) and the messages after it are still read."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.typesys import Stores, get_typestore

from app.commands.info import describe
from prism_loc import messages as m
from prism_loc.diagnostics import MAX_GAP_TICKS
from prism_loc.errors import UserError
from prism_loc.evaluation.results_mcap import ResultsRecorder
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_source import MCAP_MAGIC
from prism_loc.io.mcap_writer import Ros2McapWriter, _MessageBuilder
from prism_loc.io.replay import Replay
from prism_loc.io.ros_dicts import to_ros_dict
from prism_loc.replay.session import Session

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
LASER_SCAN, ODOMETRY = "sensor_msgs/msg/LaserScan", "nav_msgs/msg/Odometry"
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _scan(stamp: float, beams: int = 8) -> m.LaserScan:
    ranges = np.linspace(1.0, 2.0, beams, dtype=np.float32)
    return m.LaserScan(stamp, "laser", -1.0, 1.0, 2.0 / (beams - 1), 0.0, 0.1, 0.1, 10.0, ranges, ranges.copy())


def _odom(stamp: float) -> m.Odometry:
    return m.Odometry(stamp, "odom", "base", np.zeros(3), IDENTITY, np.eye(6), np.zeros(3), np.zeros(3), np.eye(6))


def _cdr(msg: object, ros_type: str) -> bytes:
    return bytes(HUMBLE.serialize_cdr(_MessageBuilder(HUMBLE).build(ros_type, to_ros_dict(msg)), ros_type))


class McapBuilder:
    """Hand-made MCAP files: any schema text under any name, several channels per topic, raw message bytes."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "wb")
        self.writer = Writer(self._file, compression=CompressionType.NONE)
        self.writer.start(profile="ros2")

    def channel(self, topic: str, ros_type: str, schema_text: str | None = None) -> int:
        text = schema_text if schema_text is not None else HUMBLE.generate_msgdef(ros_type, ros_version=2)[0]
        schema = self.writer.register_schema(ros_type, "ros2msg", text.encode())
        return self.writer.register_channel(topic, "cdr", schema)

    def add(self, channel: int, t: float, data: bytes) -> None:
        ns = round(t * 1e9)
        self.writer.add_message(channel, ns, data, ns)

    def finish(self) -> None:
        self.writer.finish()
        self._file.close()


# -- MCAP: broken files are one line naming the file ------------------------------------------------------


def test_an_mcap_of_only_its_two_magic_strings_is_one_error_line(tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(MCAP_MAGIC * 2)  # it was an OSError from seeking before the start of the file
    with pytest.raises(UserError) as error:
        open_log(path)
    assert str(error.value) == (
        f"{path}: truncated MCAP file (16 bytes between the magic strings and the end, "
        "expected at least 62 for a header and a footer)"
    )


def test_a_summary_whose_strings_are_not_utf8_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "latin.mcap"
    with Ros2McapWriter(path) as writer:
        writer.write("/scan", _scan(1.0))
    data = bytearray(path.read_bytes())
    at = data.rindex(b"/scan")  # the summary's Channel record (the last copy of the topic name)
    data[at + 3] = 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(UserError, match=r"latin\.mcap: unreadable MCAP summary \(UnicodeDecodeError: 'utf-8'") as error:
        open_log(path)
    assert "\n" not in str(error.value)


# -- MCAP: one bad message is skipped and counted --------------------------------------------------------


def test_one_message_with_corrupt_cdr_is_skipped_and_the_rest_are_read(tmp_path: Path) -> None:
    path = tmp_path / "one_bad.mcap"
    log = McapBuilder(path)
    scan, odom = log.channel("/scan", LASER_SCAN), log.channel("/odom", ODOMETRY)
    for k in range(6):
        data = _cdr(_scan(10.0 + k), LASER_SCAN)
        log.add(scan, 10.0 + k, data[:30] if k == 2 else data)  # 30 bytes: cut inside frame_id's string
        log.add(odom, 10.0 + k, _cdr(_odom(10.0 + k), ODOMETRY))
    log.finish()
    with open_log(path) as reader:
        assert [x.msg.stamp for x in reader.messages(["/scan"])] == [10.0, 11.0, 13.0, 14.0, 15.0]
        assert reader.skipped == {"/scan": 1}
        reason = reader.skip_reasons["/scan"]
        assert reason.startswith(f"/scan at log time 12.000000000 s: not a usable {LASER_SCAN} (")
        # Reading the stretch again (a seek, a second pass) does not count the same message twice.
        assert [x.msg.stamp for x in reader.messages(["/scan", "/odom"], start=11.5)].count(12.0) == 1  # the odom
        assert reader.skipped == {"/scan": 1}
        assert reader.skipped_summary() == [f"/scan: 1 message skipped (first: {reason})"]
        # The replay goes on past it, in stamp order.
        stamps = [(x.topic, x.msg.stamp) for x in Replay(reader, ["/scan", "/odom"], reorder_window=0.0)]
    assert len(stamps) == 11 and ("/scan", 12.0) not in stamps and stamps[-1][1] == 15.0


def test_a_schema_lacking_a_field_of_its_type_skips_each_message_naming_topic_and_field(tmp_path: Path) -> None:
    # A "sensor_msgs/msg/LaserScan" whose definition has every field but intensities: each message decodes
    # (the schema is consistent with the bytes) and fails conversion, which reads intensities.
    full = HUMBLE.generate_msgdef(LASER_SCAN, ros_version=2)[0]
    lacking = full.replace("float32[] intensities\n", "")
    assert lacking != full
    encode = serialize_dynamic(LASER_SCAN, lacking)[LASER_SCAN]
    path = tmp_path / "lacking.mcap"
    log = McapBuilder(path)
    scan, odom = log.channel("/scan", LASER_SCAN, lacking), log.channel("/odom", ODOMETRY)
    for k in range(4):
        fields = to_ros_dict(_scan(1.0 + k))
        del fields["intensities"]
        fields["ranges"] = fields["ranges"].tolist()
        log.add(scan, 1.0 + k, bytes(encode(fields)))
        log.add(odom, 1.0 + k, _cdr(_odom(1.0 + k), ODOMETRY))
    log.finish()
    with open_log(path) as reader:
        assert [x.topic for x in reader.messages()] == ["/odom"] * 4
        assert reader.skipped == {"/scan": 4}
        assert reader.skip_reasons["/scan"] == (
            f"/scan at log time 1.000000000 s: not a usable {LASER_SCAN} "
            "(AttributeError: 'LaserScan' object has no attribute 'intensities')"
        )


def test_one_topic_on_channels_of_two_types_is_noted_and_never_misread(tmp_path: Path) -> None:
    path = tmp_path / "two_types.mcap"
    log = McapBuilder(path)
    as_scan, as_odom = log.channel("/scan", LASER_SCAN), log.channel("/scan", ODOMETRY)
    for k in range(3):
        log.add(as_scan, 1.0 + k, _cdr(_scan(1.0 + k), LASER_SCAN))
        log.add(as_odom, 1.5 + k, _cdr(_odom(1.5 + k), ODOMETRY))
    log.finish()
    with open_log(path) as reader:
        assert reader.index.topics["/scan"].ros_type == LASER_SCAN and reader.index.topics["/scan"].count == 6
        assert reader.index.notes == [
            f"topic /scan is carried on channels of two types, {LASER_SCAN} and {ODOMETRY} (channel {as_odom}): "
            f"read as {LASER_SCAN}; its {ODOMETRY} messages are skipped and counted"
        ]
        scans = [x.msg for x in reader.messages(["/scan"])]
        assert [type(s) for s in scans] == [m.LaserScan] * 3 and [s.stamp for s in scans] == [1.0, 2.0, 3.0]
        assert reader.skipped == {"/scan": 3}
        assert reader.skip_reasons["/scan"] == (
            f"/scan at log time 1.500000000 s: not a usable {LASER_SCAN} "
            f"(its channel {as_odom} carries {ODOMETRY}, not the topic's {LASER_SCAN}; not read as the other type)"
        )
    lines = describe(path)
    assert f"note: topic /scan is carried on channels of two types, {LASER_SCAN} and {ODOMETRY}" in "\n".join(lines)


def test_a_schema_that_does_not_parse_skips_its_messages(tmp_path: Path) -> None:
    path = tmp_path / "bad_schema.mcap"
    log = McapBuilder(path)
    scan = log.channel("/scan", LASER_SCAN, "float32[ ranges\n")
    for k in range(2):
        log.add(scan, 1.0 + k, b"\x00\x01\x00\x00")
    log.finish()
    with open_log(path) as reader:
        assert list(reader.messages()) == []
        assert reader.skipped == {"/scan": 2}
        assert (
            f"not a usable {LASER_SCAN} (schema {LASER_SCAN} (id 1) cannot be parsed (" in reader.skip_reasons["/scan"]
        )


def test_an_empty_or_reversed_time_range_reads_nothing(tmp_path: Path) -> None:
    path = tmp_path / "few.mcap"
    with Ros2McapWriter(path) as writer:
        for k in range(3):
            writer.write("/scan", _scan(1.0 + k))
    with open_log(path) as reader:
        assert list(reader.messages(start=3.0, end=1.0)) == []  # mcap's iter_messages raised ValueError
        assert list(reader.messages(start=2.0, end=2.0)) == []
        assert [x.log_time for x in reader.messages(start=2.0, end=2.5)] == [2.0]


# -- info ------------------------------------------------------------------------------------------------


def test_info_rate_counts_intervals_over_each_topics_own_span(tmp_path: Path) -> None:
    path = tmp_path / "rate.mcap"
    with Ros2McapWriter(path) as writer:
        for k in range(3):
            writer.write("/scan", _scan(5.0 + 0.1 * k))  # 3 messages, 0.1 s apart: 10 Hz (count / span: 15 Hz)
        for k in range(11):
            writer.write("/odom", _odom(1.0 + 0.5 * k))  # 10 intervals in 5 s: 2 Hz over a log of 5 s
    rows = {line.split()[0]: line.split() for line in describe(path) if line.startswith("/")}
    assert rows["/scan"][2:] == ["3", "10.0", "Hz"]
    assert rows["/odom"][2:] == ["11", "2.0", "Hz"]


def test_info_rate_from_a_file_without_summary_scans_log_times(tmp_path: Path) -> None:
    path = tmp_path / "nosummary.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, use_summary_offsets=False, use_statistics=False, use_chunking=False)
        writer.start(profile="ros2")
        schema = writer.register_schema(
            LASER_SCAN, "ros2msg", HUMBLE.generate_msgdef(LASER_SCAN, ros_version=2)[0].encode()
        )
        channel = writer.register_channel("/scan", "cdr", schema)
        for k in range(5):
            ns = 2_000_000_000 + k * 250_000_000  # 4 Hz
            writer.add_message(channel, ns, _cdr(_scan(ns * 1e-9), LASER_SCAN), ns)
        writer.finish()
    lines = describe(path)
    assert [line.split()[2:] for line in lines if line.startswith("/scan")] == [["5", "4.0", "Hz"]]
    assert any(line.startswith("note: the file has no summary section") for line in lines)


# -- rosbags formats: broken files name the file, one bad message is skipped --------------------------------


def _ros1_bag(path: Path, raws: list[bytes], msgtype: str = LASER_SCAN) -> None:
    from rosbags.rosbag1 import Writer as Ros1Writer

    with Ros1Writer(path) as writer:
        connection = writer.add_connection("/scan", msgtype, typestore=get_typestore(Stores.ROS1_NOETIC))
        for k, raw in enumerate(raws):
            writer.write(connection, 1_000_000_000 * (k + 1), raw)


def _ros1_scan(stamp: float) -> bytes:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    fields = to_ros_dict(_scan(stamp))
    fields["header"]["seq"] = 0
    return bytes(noetic.serialize_ros1(_MessageBuilder(noetic).build(LASER_SCAN, fields), LASER_SCAN))


def test_one_undeserialisable_message_in_a_ros1_bag_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "one_bad.bag"
    raws = [_ros1_scan(float(k + 1)) for k in range(4)]
    raws[1] = raws[1][:10]
    _ros1_bag(path, raws)
    with open_log(path) as reader:
        assert [x.msg.stamp for x in reader.messages()] == [1.0, 3.0, 4.0]
        assert reader.skipped == {"/scan": 1}
        assert reader.skip_reasons["/scan"].startswith(f"/scan at log time 2.000000000 s: not a usable {LASER_SCAN} (")


def _sqlite_bag(folder: Path) -> Path:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Ros2Writer

    with Ros2Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/scan", LASER_SCAN, typestore=HUMBLE)
        for k in range(3):
            writer.write(connection, 1_000_000_000 * (k + 1), _cdr(_scan(float(k + 1)), LASER_SCAN))
    return next(folder.glob("*.db3"))


@pytest.mark.parametrize(
    ("name", "cut", "expected"),
    [
        ("empty.db3", 0, r"empty\.db3: cannot read this sqlite3 log \(Cannot open database .* missing tables"),
        ("cut.db3", 1000, r"cut\.db3: cannot read this sqlite3 log \(Cannot open database .*malformed"),
        ("empty.bag", 0, r"empty\.bag: cannot read this ros1-bag log \(File '.*' seems to be empty"),
        ("cut.bag", 200, r"cut\.bag: cannot read this ros1-bag log \("),
        ("head.bag", 13, r"head\.bag: cannot read this ros1-bag log \(Header could not be read from file"),
    ],
)
def test_empty_and_truncated_bags_name_the_file(tmp_path: Path, name: str, cut: int, expected: str) -> None:
    good = tmp_path / ("good.bag" if name.endswith(".bag") else "good")
    source = _sqlite_bag(good) if name.endswith(".db3") else (_ros1_bag(good, [_ros1_scan(1.0)] * 3) or good)
    path = tmp_path / name
    path.write_bytes(source.read_bytes()[:cut])
    with pytest.raises(UserError, match=expected) as error:
        open_log(path)
    assert "\n" not in str(error.value)


def test_sqlite_folder_reads_and_its_broken_copies_name_the_file(tmp_path: Path) -> None:
    db = _sqlite_bag(tmp_path / "bag")
    with open_log(tmp_path / "bag") as reader:
        assert [x.msg.stamp for x in reader.messages()] == [1.0, 2.0, 3.0] and reader.skipped == {}
    metadata = tmp_path / "bag" / "metadata.yaml"
    db.write_bytes(b"")
    with pytest.raises(UserError, match=r"bag: cannot read this rosbag2-sqlite3 log \(Cannot open database"):
        open_log(tmp_path / "bag")
    db.unlink()
    with pytest.raises(UserError, match=rf"metadata\.yaml: lists {db.name}, not found in .*bag$"):
        open_log(tmp_path / "bag")
    metadata.write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: {a: 1}\n")
    with pytest.raises(
        UserError, match=r"metadata\.yaml: relative_file_paths must be a list of file names, not \{'a': 1\}"
    ):
        open_log(tmp_path / "bag")
    metadata.write_bytes(b"\xff\xfe\x00 not yaml")
    with pytest.raises(UserError, match=r"metadata\.yaml: not UTF-8 text: byte 0 is 0xff"):
        open_log(tmp_path / "bag")
    metadata.write_text("just: a mapping\n")
    with pytest.raises(
        UserError, match=r"metadata\.yaml: not rosbag2 metadata \(expected rosbag2_bagfile_information\)"
    ):
        open_log(tmp_path / "bag")


# -- stamps that do not fit the log: skipped and counted, and the replay's periodic work stays bounded ---------


@pytest.fixture(scope="module")
def short_world(tmp_path_factory: pytest.TempPathFactory):
    from sim_fixtures import make_sim_world

    return make_sim_world(tmp_path_factory, duration=6.0)


def _copy_changed(world, path: Path, change) -> Path:
    """The world's log with `change(topic, k-th message on it, LogMessage) -> (log time, msg)` applied."""
    seen: dict[str, int] = {}
    with open_log(world.log_path) as reader, Ros2McapWriter(path) as writer:
        for item in reader.messages():
            k = seen[item.topic] = seen.get(item.topic, -1) + 1
            log_time, msg = change(item.topic, k, item)
            writer.write(item.topic, msg, log_time=log_time)
    return path


def _stamps_moved(by: dict[tuple[str, int], float]):
    """Change the stamp of the k-th message on a topic by `by[topic, k]` s, keeping its log time."""

    def change(topic: str, k: int, item):
        moved = (topic, k) in by
        return item.log_time, dataclasses.replace(item.msg, stamp=item.msg.stamp + by[topic, k]) if moved else item.msg

    return change


def test_a_stamp_far_ahead_or_out_of_order_is_skipped_and_counted_and_the_replay_ends(short_world, tmp_path) -> None:
    # /odom 20 stamped 1e5 s ahead of its log time: it was replayed last, and the session then emitted one
    # diagnostic per second of the gap (92 s and 348 MB for +1e5 s, hours for +1e7 s; issue 20).
    # /scan 30 stamped 3 s back: older than what was already replayed, beyond the 0.5 s reorder window, so it
    # cannot be replayed in order; it was dropped silently (Replay.late only) and the status said OK.
    moved = _stamps_moved({("/odom", 20): 1e5, ("/scan", 30): -3.0})
    path = _copy_changed(short_world, tmp_path / "stamps.mcap", moved)
    session = Session(path, grid=short_world.grid)
    session.run_to_end()
    skipped = session.skipped_messages()
    assert skipped["per_topic"] == {"/odom": 1, "/scan": 1}
    assert skipped["reasons"]["/odom"].endswith(
        "header.stamp is 100000 s ahead of its log time 1700000000.667 s; expected at most 60 s ahead "
        "(a message is logged after it is stamped))"
    )
    # 2.6 s: the scan is logged at 3.1 s (with its last beam), when what was released is stamped up to 3.1 - 0.5 s
    assert skipped["reasons"]["/scan"] == (
        "/scan at log time 1700000003.099999905 s: stamp 1700000000.000 s is 2.6 s before one already replayed "
        "(out of order by more than the 0.5 s reorder window)"
    )
    assert session.replay_stats["late"] == {"/scan": 1}
    counts = {topic: info.count for topic, info in open_log(short_world.log_path).index.topics.items()}
    assert (session.counts["/odom"], session.counts["/scan"]) == (counts["/odom"] - 1, counts["/scan"] - 1)
    # one tick per second of the 6 s log and its end (0..6), not 100,000
    assert [t - session.start for t, _ in session.diagnostic_timeline()] == [float(k) for k in range(7)]
    assert session.state().level == "WARN"
    session.seek(session.start + 0.5)  # both replayed again after a seek: still counted once
    session.run_to_end()
    assert session.skipped_messages()["count"] == 2


def test_a_long_silent_gap_costs_a_bounded_number_of_diagnostic_ticks(short_world, tmp_path: Path) -> None:
    # Everything after 3 s logged (and stamped) 10,000 s later: a real pause, read as such. The ticks of the gap
    # are its first MAX_GAP_TICKS - 1 and its last, so the work is bounded by the messages, not the span.
    def change(topic: str, k: int, item):
        if item.log_time < short_world.start_stamp + 3.0 or isinstance(item.msg, m.TFMessage) and item.msg.static:
            return item.log_time, item.msg
        msg = item.msg
        if isinstance(msg, m.TFMessage):
            moved = [dataclasses.replace(t, stamp=t.stamp + 1e4) for t in msg.transforms]
            return item.log_time + 1e4, dataclasses.replace(msg, transforms=moved)
        return item.log_time + 1e4, dataclasses.replace(msg, stamp=msg.stamp + 1e4)

    path = _copy_changed(short_world, tmp_path / "gap.mcap", change)
    session = Session(path, grid=short_world.grid)
    recorder = ResultsRecorder(session)  # evaluate's 1 Hz /diagnostics of localization.mcap: the same bound
    while (result := session.step()) is not None:
        recorder.after_step(result)
    recorder.finish()
    assert session.skipped_messages()["count"] == 0
    ticks = [round(t - session.start) for t, _ in session.diagnostic_timeline()]
    gap_first = [3 + k for k in range(MAX_GAP_TICKS - 1)]  # the gap opens after the tick at 2 s
    assert ticks == [0, 1, 2, *gap_first, 10002, 10003, 10004, 10005, 10006]
    written = [round(tick - session.start) for tick, *_ in recorder.diagnostics]
    # before the gap every second; of the gap its first MAX_GAP_TICKS - 1 ticks and its last (10,002 s); then to the end
    assert written[:4] == [0, 1, 2, 3] and 10002 in written and written[-1] == round(session.end - session.start)
    assert len(written) < 2 * MAX_GAP_TICKS  # not one per second of the 10,006 s span
    assert written == sorted(set(written))

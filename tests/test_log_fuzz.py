"""Property: whatever bytes an MCAP file holds, open_log + reading every message + `info` raise nothing but
UserError (one line, naming the file); a bad message is skipped and counted. Hypothesis mutates two small
valid logs (bit flips, byte-range overwrites, duplicated ranges, truncation); the minimised crashers found
so far are kept in tests/corpus/logs/ (see its README) and checked exactly."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from app.commands.info import describe
from prism_loc import messages as m
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.message_checks import STAMP_LEAD_MAX
from prism_loc.io.replay import Replay, stamp_of

CORPUS = Path(__file__).parent / "corpus" / "logs"
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
# Per seed. Measured on the shared 2-core machine: 2 x 1000 examples took 9.5 s of CPU and 28 s of wall time
# at load average 7; 2 x 800 keep the file under ~25 s there. PRISM_FUZZ_EXAMPLES=20000 digs deeper by hand.
EXAMPLES = int(os.environ.get("PRISM_FUZZ_EXAMPLES", "800"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,  # the same examples every run: a failure here is reproducible, never flaky
    database=None,  # no .hypothesis folder in the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _write_seed(path: Path) -> None:
    """A few messages of the types the estimators read: LaserScan, Odometry, TF and static TF."""
    with Ros2McapWriter(path) as writer:
        writer.write(
            "/tf_static",
            m.TFMessage([m.Transform(1.0, "base", "laser", np.array([0.1, 0, 0.2]), IDENTITY)], static=True),
        )
        for k in range(4):
            t = 1.0 + 0.1 * k
            ranges = np.linspace(1.0, 3.0, 16, dtype=np.float32)
            writer.write(
                "/scan", m.LaserScan(t, "laser", -1.0, 1.0, 2.0 / 15, 0.0, 0.1, 0.1, 10.0, ranges, ranges.copy())
            )
            position = np.array([0.1 * k, 0.0, 0.0])
            writer.write(
                "/odom",
                m.Odometry(t, "odom", "base", position, IDENTITY, np.eye(6), np.zeros(3), np.zeros(3), np.eye(6)),
            )
            writer.write("/tf", m.TFMessage([m.Transform(t, "odom", "base", position, IDENTITY)], static=False))


def _uncompressed_copy(source: Path, path: Path) -> None:
    """The same log without compression and in 700-byte chunks: mutations then reach the CDR of single
    messages and the chunk index (seeking), not only zstd frames that fail as a whole."""
    with open(source, "rb") as f, open(path, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        writer = Writer(out, compression=CompressionType.NONE, chunk_size=700)
        writer.start(profile="ros2")
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {
            i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
            for i, c in summary.channels.items()
        }
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()


@pytest.fixture(scope="session")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("fuzz_seeds")
    _write_seed(folder / "zstd.mcap")
    _uncompressed_copy(folder / "zstd.mcap", folder / "plain.mcap")
    return {name: (folder / f"{name}.mcap").read_bytes() for name in ("zstd", "plain")}


@pytest.fixture(scope="session")
def case_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "case.mcap"


def test_the_seeds_read_back_whole(seeds: dict[str, bytes], case_path: Path) -> None:
    # Without this the property below could pass on seeds the reader already refuses.
    for data in seeds.values():
        case_path.write_bytes(data)
        with open_log(case_path) as reader:
            topics = [x.topic for x in reader.messages()]
            assert reader.skipped == {}
        assert sorted(topics) == sorted(["/tf_static"] + ["/scan", "/odom", "/tf"] * 4)
    assert len(seeds["zstd"]) < 8000 and len(seeds["plain"]) < 20000


POSITION = st.integers(min_value=0, max_value=2**31)  # taken modulo the file's length
MUTATION = st.one_of(
    st.tuples(st.just("flip"), POSITION, st.integers(0, 7)),
    st.tuples(st.just("overwrite"), POSITION, st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("duplicate"), POSITION, st.integers(1, 64), POSITION),
    st.tuples(st.just("truncate"), POSITION),
)


def mutate(data: bytes, mutations: list[tuple]) -> bytes:
    out = bytearray(data)
    for mutation in mutations:
        if not out:
            break
        kind, at = mutation[0], mutation[1] % len(out)
        if kind == "flip":
            out[at] ^= 1 << mutation[2]
        elif kind == "overwrite":
            out[at : at + len(mutation[2])] = mutation[2][: len(out) - at]
        elif kind == "duplicate":
            piece = bytes(out[at : at + mutation[2]])
            insert = mutation[3] % len(out)
            out[insert:insert] = piece
        else:
            del out[at:]
    return bytes(out)


def read_everything(path: Path) -> None:
    """What a user can do with a log: info, open it, read every message, seek to the middle, list skips."""
    try:
        with open_log(path) as reader:
            for message in reader.messages():
                assert message.topic in reader.index.topics
            list(reader.messages(start=reader.index.start + 0.15))  # seek by the chunk index
            reader.static_transforms()
            for topic, reason in reader.skip_reasons.items():
                assert reason.startswith(f"{topic} at log time ") and "\n" not in reason
            assert len(reader.skipped_summary()) == len(reader.skipped)
    except UserError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc), str(exc)
    try:
        describe(path)
    except UserError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc), str(exc)


@pytest.mark.parametrize("seed", ["zstd", "plain"])
@FUZZ
@given(mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_mutated_mcap_raises_only_user_errors(
    seeds: dict[str, bytes], case_path: Path, seed: str, mutations: list[tuple]
) -> None:
    case_path.write_bytes(mutate(seeds[seed], mutations))
    read_everything(case_path)


# -- the bundled samples, uncompressed: mutations reach stamps and message contents ----------------------------

SAMPLES = Path(__file__).resolve().parents[1] / "maps"
# (sample, s of it kept): a few messages of every type the sample carries (2D: 5 scans; 3D: 2 clouds, 8 IMU,
# 1 fix), without the 2D sample's 0.76 MB /map, where nearly every mutation would land otherwise.
SAMPLE_SLICES = {"sample": 0.45, "sample3d": 0.15}
# Per slice. The slices are 50 and 108 kB, so an example costs more than one of the 8 kB seeds above: 2 x 120
# examples took 62 s of wall time at load average 20; 2 x 40 keep them near 20 s.
SAMPLE_EXAMPLES = max(1, EXAMPLES // 20)


def _sample_slice(name: str, path: Path) -> None:
    """The first SAMPLE_SLICES[name] s of a bundled sample, uncompressed in 700-byte chunks (as _uncompressed_copy)."""
    with open_log(SAMPLES / name / "drive.mcap") as reader, open(path, "wb") as out:
        writer = Writer(out, compression=CompressionType.NONE, chunk_size=700)
        writer.start(profile="ros2")
        with open(reader.path, "rb") as f:
            source = make_reader(f).get_summary()
        schemas = {i: writer.register_schema(x.name, x.encoding, x.data) for i, x in source.schemas.items()}
        channels = {
            c.topic: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
            for c in source.channels.values()
            if c.topic != "/map"
        }
        end_ns = round((reader.index.start + SAMPLE_SLICES[name]) * 1e9)
        with open(reader.path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(ending_before=end_ns):
                if channel.topic in channels:
                    writer.add_message(channels[channel.topic], message.log_time, message.data, message.publish_time)
        writer.finish()


@pytest.fixture(scope="session")
def sample_slices(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("fuzz_samples")
    for name in SAMPLE_SLICES:
        if not (SAMPLES / name / "drive.mcap").exists():
            pytest.skip(f"maps/{name}/drive.mcap is missing from this checkout")
        _sample_slice(name, folder / f"{name}.mcap")
    return {name: (folder / f"{name}.mcap").read_bytes() for name in SAMPLE_SLICES}


def test_the_sample_slices_read_back_whole(sample_slices: dict[str, bytes], case_path: Path) -> None:
    for name, data in sample_slices.items():
        case_path.write_bytes(data)
        with open_log(case_path) as reader:
            types = {x.ros_type.rsplit("/", 1)[-1] for x in reader.messages()}
            assert reader.skipped == {}
        expected = {"LaserScan", "Twist"} if name == "sample" else {"PointCloud2", "Imu", "NavSatFix"}
        assert expected | {"Odometry", "TFMessage", "PoseStamped"} <= types, name
        assert len(data) < 150_000  # 50 kB and 108 kB


def replay_in_order(path: Path) -> None:
    """What a session relies on: the replay yields stamps in order, none far ahead of its log time."""
    try:
        with open_log(path) as reader:
            last = -math.inf
            for item in Replay(reader, [t for t in reader.index.topics if t not in reader.unsupported_topics]):
                if isinstance(item.msg, m.TFMessage) and item.msg.static:
                    continue
                stamp = stamp_of(item.msg)
                assert stamp >= last and stamp - item.log_time <= STAMP_LEAD_MAX, (item.topic, stamp, item.log_time)
                last = stamp
    except UserError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc), str(exc)


@pytest.mark.parametrize("name", sorted(SAMPLE_SLICES))
@settings(FUZZ, max_examples=SAMPLE_EXAMPLES)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_mutated_sample_logs_raise_only_user_errors_and_replay_in_order(
    sample_slices: dict[str, bytes], case_path: Path, name: str, mutations: list[tuple]
) -> None:
    case_path.write_bytes(mutate(sample_slices[name], mutations))
    read_everything(case_path)
    replay_in_order(case_path)


# -- the regression corpus -------------------------------------------------------------------------------

SUMMARY = "unreadable MCAP summary"
CORPUS_ERRORS = {
    "summary_string_not_utf8.mcap": f"{SUMMARY} (UnicodeDecodeError: 'utf-8' codec can't decode byte 0xde in "
    "position 32: invalid continuation byte)",
    "summary_record_cut_short.mcap": f"{SUMMARY} (struct.error: unpack requires a buffer of 8 bytes)",
    "footer_summary_start_past_end.mcap": "corrupt MCAP footer (summary_start is byte 1125899906843850, expected 0 "
    "or a byte before the footer at 5754)",
    "footer_summary_start_beyond_int64.mcap": "corrupt MCAP footer (summary_start is byte 16285016252571714762, "
    "expected 0 or a byte before the footer at 5754)",
}
ATTRIBUTE = "not a usable {type} (AttributeError: '{cls}' object has no attribute '{field}')"
CORPUS_SKIPS = {
    "scan_schema_field_renamed.mcap": (
        "/scan",
        2,
        ATTRIBUTE.format(type="sensor_msgs/msg/LaserScan", cls="LaserScan", field="intensities"),
        "1.000000000",
    ),
    "odometry_schema_field_renamed.mcap": (
        "/odom",
        2,
        ATTRIBUTE.format(type="nav_msgs/msg/Odometry", cls="Odometry", field="child_frame_id"),
        "1.000000000",
    ),
    "tf_schema_field_renamed.mcap": (
        "/tf",
        2,
        ATTRIBUTE.format(type="tf2_msgs/msg/TFMessage", cls="TransformStamped", field="child_frame_id"),
        "1.000000000",
    ),
    "scan_frame_id_length_wrong.mcap": (
        "/scan",
        1,
        "not a usable sensor_msgs/msg/LaserScan (UnicodeDecodeError: 'utf-8' codec can't decode byte 0x80 in "
        "position 10: invalid start byte)",
        "1.100000000",
    ),
}


def test_the_corpus_is_all_checked() -> None:
    assert sorted(p.name for p in CORPUS.glob("*.mcap")) == sorted([*CORPUS_ERRORS, *CORPUS_SKIPS])
    assert max(p.stat().st_size for p in CORPUS.glob("*.mcap")) < 12_000


@pytest.mark.parametrize("name", sorted(CORPUS_ERRORS))
def test_corpus_file_is_one_error_line(name: str) -> None:
    path = CORPUS / name
    with pytest.raises(UserError) as error:
        open_log(path)
    assert str(error.value) == f"{path}: {CORPUS_ERRORS[name]}"
    with pytest.raises(UserError):
        describe(path)


@pytest.mark.parametrize("name", sorted(CORPUS_SKIPS))
def test_corpus_file_skips_and_counts(name: str) -> None:
    topic, count, reason, log_time = CORPUS_SKIPS[name]
    with open_log(CORPUS / name) as reader:
        read = [(x.topic, round(x.log_time, 3)) for x in reader.messages()]
        assert reader.skipped == {topic: count}
        assert reader.skip_reasons == {topic: f"{topic} at log time {log_time} s: {reason}"}
    # Every other message (3 topics at 1.0 s and 1.1 s) is still read, in log-time order.
    skipped_at = {1.0, 1.1} if count == 2 else {float(log_time)}
    every = [(t, when) for when in (1.0, 1.1) for t in ("/scan", "/odom", "/tf")]
    assert read == [(t, when) for t, when in every if not (t == topic and when in skipped_at)]
    # info still describes the file from its index: the topic and its 2 messages.
    assert [line.split()[:3] for line in describe(CORPUS / name) if line.startswith(topic + " ")] == [
        [topic, reader.index.topics[topic].ros_type, "2"]
    ]

"""A log stamped on another clock than it was logged on (prism_loc.io.log_base, "The stamps' clock"): `ros2 bag play` +
`ros2 bag record` keeps the first recording's header stamps under new log times, and such a log must replay as the
original does. The Olin TurtleBot 4 take 1 re-recording in ../shared/data replayed with 254 of 588 /odom dropped as
out of order and no filter update before."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from app.commands import evaluate, info
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay, stamp_of

SAMPLE = Path(__file__).resolve().parent.parent / "maps" / "sample"
THREE_YEARS = 3 * 365 * 86400  # s: take 1 was re-recorded 3.07 years after it was stamped


def relogged(source: Path, out: Path, shift_s: float) -> Path:
    """`source` with every log (and publish) time moved by `shift_s`, the message bytes and their stamps unchanged:
    what a re-recording writes (messages arrive in the order they are played, which is the source's log order)."""
    shift = round(shift_s * 1e9)
    with open(source, "rb") as fin, open(out, "wb") as fout:
        writer = Writer(fout)
        writer.start(profile="ros2", library="tests/test_stamp_clock.py")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(fin).iter_messages(log_time_order=True):
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            writer.add_message(
                channels[channel.id], message.log_time + shift, message.data, message.publish_time + shift
            )
        writer.finish()
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("stamp_clock")
    source = SAMPLE / "drive.mcap"
    return {
        "original": source,
        "re-recorded": relogged(source, folder / "rerecorded.mcap", THREE_YEARS),
        "recorder behind": relogged(source, folder / "behind.mcap", -86400.0),  # stamps a day ahead of log time
    }


def _evaluate(log: Path, out: Path) -> bytes:
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    args = parser.parse_args(["--map", str(SAMPLE / "map.yaml"), "--log", str(log), "--out", str(out)])
    assert evaluate.run(args) == 0
    return (out / "trajectory.tum").read_bytes()


def test_a_log_recorded_as_stamped_keeps_its_own_clock(logs):
    with open_log(logs["original"]) as reader:
        assert reader.clock_offset == 0.0  # the sample's stamps lag their log times by transport delays only
        assert not any("stamps' clock" in note for note in reader.index.notes)


@pytest.mark.parametrize("kind, shift", [("re-recorded", THREE_YEARS), ("recorder behind", -86400.0)])
def test_a_log_on_another_clock_is_read_on_its_stamps_clock(logs, kind, shift):
    with open_log(logs["original"]) as original, open_log(logs[kind]) as moved:
        assert moved.clock_offset == pytest.approx(shift, abs=1e-6)
        assert moved.index.start == pytest.approx(original.index.start, abs=1e-6)
        assert moved.index.end == pytest.approx(original.index.end, abs=1e-6)
        t = original.index.start + 0.4 * original.index.duration  # a seek: the same suffix, message for message
        topics = ["/scan", "/odom", "/tf"]
        seen = [
            [(m.topic, stamp_of(m.msg)) for m in Replay(r, topics, start=t, reorder_window=0.5)]
            for r in (original, moved)
        ]
        assert seen[0] == seen[1] and len(seen[0]) > 100  # a real suffix: 2519 messages in the sample's last 36 s
        assert moved.skipped == {}
        side = "behind" if shift > 0 else "ahead of"
        described = "\n".join(info.describe_log(moved))
        assert f"{abs(shift):.3f} s {side} the log times" in described  # `info` says which clock it reads


def test_a_re_recorded_log_localizes_as_the_original_does(logs, tmp_path):
    original = _evaluate(logs["original"], tmp_path / "original")
    assert _evaluate(logs["re-recorded"], tmp_path / "re-recorded") == original  # bit for bit, at the same stamps

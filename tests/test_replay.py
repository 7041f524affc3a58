"""Replay: stamp order within the reorder window, late and zero-stamped messages, static TF, progress,
and the seek contract (start=t yields the stamp > t part of the full replay, read from about t)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prism_loc import messages as m
from prism_loc.io.log_reader import open_log
from prism_loc.io.mcap_writer import Ros2McapWriter
from prism_loc.io.replay import STAMP_LEAD_TOLERANCE, Replay, stamp_of

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
TOPICS = ["/scan", "/odom", "/tf", "/tf_static"]


def _odom(stamp: float) -> m.Odometry:
    return m.Odometry(
        stamp,
        "odom",
        "base_link",
        np.array([stamp, 0.0, 0.0]),
        IDENTITY,
        np.eye(6),
        np.zeros(3),
        np.zeros(3),
        np.eye(6),
    )


def _scan(stamp: float) -> m.LaserScan:
    ranges = np.full(4, stamp, np.float32)
    return m.LaserScan(stamp, "laser", 0.0, 1.5, 0.5, 0.0, 0.1, 0.1, 30.0, ranges, np.zeros(0, np.float32))


def _tf(stamp: float, static: bool = False) -> m.TFMessage:
    return m.TFMessage(
        [
            m.Transform(
                stamp, "base_link" if static else "odom", "laser" if static else "base_link", np.zeros(3), IDENTITY
            )
        ],
        static,
    )


def _write(path: Path, items: list[tuple[str, object, float]]) -> Path:
    """items: (topic, message, log time s), written in log-time order as a recorder would."""
    with Ros2McapWriter(path) as writer:
        for topic, msg, log_time in sorted(items, key=lambda item: item[2]):
            writer.write(topic, msg, log_time)
    return path


def _key(item) -> tuple[str, float, float]:
    return item.topic, round(stamp_of(item.msg), 9), round(item.log_time, 9)


@pytest.fixture(scope="module")
def shuffled_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[str, object, float]]]:
    """30 s: odom 50 Hz lagging 0-80 ms (uniform, seeded), scans 10 Hz lagging 5 ms, tf with odom, one static TF."""
    rng = np.random.default_rng(3)
    items: list[tuple[str, object, float]] = [("/tf_static", _tf(0.0, static=True), 100.0)]
    for k in range(1500):
        stamp = 100.0 + 0.02 * k
        lag = float(rng.uniform(0.0, 0.08))
        items += [("/odom", _odom(stamp), stamp + lag), ("/tf", _tf(stamp), stamp + lag)]
        if k % 5 == 0:
            items.append(("/scan", _scan(stamp + 0.001), stamp + 0.006))
    return _write(tmp_path_factory.mktemp("replay") / "shuffled.mcap", items), items


def test_shuffled_stamps_come_out_sorted_with_nothing_lost(shuffled_log) -> None:
    path, items = shuffled_log
    with open_log(path) as reader:
        log_order = [x.topic for x in reader.messages(TOPICS)]
        replay = Replay(reader, TOPICS, reorder_window=0.1)
        out = list(replay)
    assert len(out) == len(items) == len(log_order)
    dynamic = [stamp_of(x.msg) for x in out if x.topic != "/tf_static"]
    assert np.all(np.diff(dynamic) >= 0)
    assert log_order[:6] != [x.topic for x in out[:6]]  # the log really was out of stamp order
    assert replay.late == {} and replay.dropped_zero_stamps == {} and replay.ahead == 0
    assert out[0].topic == "/tf_static" and out[0].msg.static  # timeless: passed on at once, zero stamp kept
    # Odometry and its TF share stamps: ties keep log order (both logged at the same time, odom first).
    pairs = [(a.topic, b.topic) for a, b in zip(out, out[1:], strict=False) if stamp_of(a.msg) == stamp_of(b.msg)]
    assert pairs and set(pairs) == {("/odom", "/tf")}


def test_a_window_too_small_drops_and_counts_late_messages(shuffled_log) -> None:
    path, items = shuffled_log
    with open_log(path) as reader:
        replay = Replay(reader, TOPICS, reorder_window=0.02)
        out = list(replay)
    dynamic = [stamp_of(x.msg) for x in out if x.topic != "/tf_static"]
    assert np.all(np.diff(dynamic) >= 0)  # still sorted: late ones were dropped, not yielded out of order
    late = sum(replay.late.values())
    assert late > 0 and set(replay.late) <= {"/odom", "/tf"}  # scans lag 5 ms < 20 ms: never late
    assert len(out) + late == len(items)


def test_one_message_beyond_the_window_is_late(tmp_path: Path) -> None:
    # Scans at 1.0 .. 1.5 s logged on time; odom stamped 1.2 s logged at 1.5 s (0.3 s lag > 0.1 s window):
    # the scan at 1.3 s was released when the log clock passed 1.4 s, so the odom can no longer go in order.
    items = [("/scan", _scan(1.0 + 0.1 * k), 1.0 + 0.1 * k) for k in range(6)] + [("/odom", _odom(1.2), 1.5 + 1e-3)]
    with open_log(_write(tmp_path / "late.mcap", items)) as reader:
        replay = Replay(reader, ["/scan", "/odom"])
        out = [_key(x)[:2] for x in replay]
    assert replay.late == {"/odom": 1}
    assert out == [("/scan", round(1.0 + 0.1 * k, 9)) for k in range(6)]


def test_zero_stamps_are_dropped_and_counted(tmp_path: Path) -> None:
    items = [
        ("/odom", _odom(0.0), 5.0),
        ("/odom", _odom(5.1), 5.1),
        ("/scan", _scan(0.0), 5.2),
        ("/odom", _odom(0.0), 5.3),
        ("/tf_static", _tf(0.0, static=True), 5.4),
    ]
    with open_log(_write(tmp_path / "zero.mcap", items)) as reader:
        replay = Replay(reader, ["/odom", "/scan", "/tf_static"])
        out = [_key(x)[:2] for x in replay]
    assert replay.dropped_zero_stamps == {"/odom": 2, "/scan": 1}
    assert out == [("/odom", 5.1), ("/tf_static", 0.0)]  # a static transform's zero stamp is not "unset"


def test_seek_yields_the_suffix_of_the_full_replay(shuffled_log) -> None:
    path, _ = shuffled_log
    with open_log(path) as reader:
        full = [_key(x) for x in Replay(reader, TOPICS)]
        for t in (100.0, 108.33, 115.001, 129.97, 200.0):
            resumed = Replay(reader, TOPICS, start=t)
            got = [_key(x) for x in resumed]
            assert got == [k for k in full if k[1] > t], t
            assert resumed.read_from == pytest.approx(t - STAMP_LEAD_TOLERANCE)


def test_seek_reads_from_about_t_not_the_beginning(shuffled_log) -> None:
    path, _ = shuffled_log
    with open_log(path) as reader:
        asked = []
        original = reader.messages

        def spy(topics=None, start=None, end=None):
            asked.append(start)
            for item in original(topics, start, end):
                asked.append(item.log_time)
                yield item

        reader.messages = spy
        list(Replay(reader, TOPICS, start=120.0))
    assert asked[0] == pytest.approx(120.0 - STAMP_LEAD_TOLERANCE)
    assert min(asked[1:]) >= 120.0 - STAMP_LEAD_TOLERANCE


def test_seek_on_the_olin_bag_matches_the_full_replay(shared_data: Path) -> None:
    # /odom there lags its log time by 45-316 ms and /tf by up to 5 s, so late drops happen too.
    with open_log(shared_data / "olin-mac-turtlebot4/macfirst_floor_take_2.mcap") as reader:
        replay = Replay(reader, TOPICS)
        full = [_key(x) for x in replay]
        assert replay.late == {"/tf": 61, "/odom": 31}  # counted with the default 0.1 s window
        assert len(full) == 920 + 953 + 357 + 2 - 92
        for offset in (7.5, 30.0):
            t = reader.index.start + offset
            assert [_key(x) for x in Replay(reader, TOPICS, start=t)] == [k for k in full if k[1] > t]


def test_progress_runs_from_zero_to_one_over_the_log_span(shuffled_log) -> None:
    path, _ = shuffled_log
    with open_log(path) as reader:
        replay = Replay(reader, TOPICS)
        assert replay.progress == 0.0
        seen = []
        for item in replay:
            seen.append((item.log_time, replay.progress))
        assert replay.progress == 1.0
    values = np.array([p for _, p in seen])
    assert np.all(np.diff(values) >= 0) and values[0] < 0.01
    middle = next(p for t, p in seen if t >= 115.0)  # the log spans 100.0 .. ~130.06 s
    assert middle == pytest.approx(0.5, abs=0.01)


def test_stamp_of_each_kind() -> None:
    assert stamp_of(_scan(3.5)) == 3.5
    two = m.TFMessage(
        [m.Transform(2.0, "a", "b", np.zeros(3), IDENTITY), m.Transform(1.0, "a", "c", np.zeros(3), IDENTITY)], False
    )
    assert stamp_of(two) == 2.0  # the first transform's
    assert stamp_of(m.Twist(7.25, np.zeros(3), np.zeros(3))) == 7.25
    with pytest.raises(ValueError, match="reorder_window"):
        Replay(None, [], reorder_window=-1.0)

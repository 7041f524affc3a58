"""What every log reader offers, whatever the file format: an index, converted messages, topic lookup.

A concrete reader (MCAP, rosbags) supplies the index and, in log-time order, each message's topic, log
time and a function that decodes it; this base decodes and converts them to `prism_loc.messages`
dataclasses, refuses unsupported topics by name, and finds topics by type.

The stamps' clock: a log whose header stamps sit more than `CLOCK_OFFSET_MIN` from their log times (the median over
its first messages) was stamped on another clock than it was logged on. `ros2 bag play` + `ros2 bag record` keeps
the first recording's stamps under new log times (a re-recorded log); a simulator's time logged on wall time does
the same. Such a log is read on the stamps' clock: every log time (messages, index, seeks) is shifted by
`clock_offset`, once, here, so replay order, seeks and the timeline all stay in the clock the estimators use. Without
it a re-recorded log replays in arrival order and drops what comes out of stamp order (the Olin take 1 re-recording:
254 of 588 /odom and 252 /tf dropped, no filter update).

Skip and count: one message that cannot be decoded or converted (corrupt CDR, a schema whose fields differ
from the type it names, a `BadMessage` from a converter) is skipped, counted in `skipped` (topic -> count)
with the first reason per topic in `skip_reasons`, and the iteration goes on. A broken file (a chunk that
does not decompress, a truncated record) is still one `UserError` naming the file: the subclass raises it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from prism_loc.errors import UserError
from prism_loc.io.ros_convert import from_ros, is_supported, normalize_ros_type, stamp_from_ros
from prism_loc.messages import Transform

# Topic names a ROS 2 system uses by convention (REP-105 / nav2 / robot_localization defaults):
# find_topic prefers them when several topics carry the asked type.
CONVENTIONAL_TOPICS = ("/scan", "/odom", "/tf", "/tf_static", "/map", "/initialpose", "/ground_truth")


@dataclass
class TopicInfo:
    name: str
    ros_type: str  # ROS 2 spelling, e.g. sensor_msgs/msg/LaserScan (ROS 1 names are normalised)
    count: int


@dataclass
class LogIndex:
    path: str
    format: str  # "mcap", "rosbag2-mcap", "rosbag2-sqlite3", "sqlite3", "ros1-bag"
    topics: dict[str, TopicInfo]
    start: float  # s, log time of the first message
    end: float  # s, log time of the last message
    duration: float  # s
    notes: list[str] = field(default_factory=list)  # e.g. "no summary: indexed by scanning the file"


@dataclass
class LogMessage:
    topic: str
    ros_type: str
    log_time: float  # s
    msg: Any  # a prism_loc.messages dataclass


# What decoding or converting ONE message raises when its bytes or its schema are wrong: CDR readers index
# past the end (IndexError, struct.error), read bad UTF-8 (UnicodeDecodeError, a ValueError), meet a
# sequence length numpy refuses (ValueError, OverflowError, MemoryError); a schema lacking a field the
# converter reads gives AttributeError, a field of another type TypeError; converters raise BadMessage.
# NotImplementedError: mcap_ros2 cannot decode wstring fields. A reader turns its own decoder's errors
# into BadMessage.
MESSAGE_ERRORS: tuple[type[BaseException], ...] = (
    UserError,
    AttributeError,
    TypeError,
    ValueError,
    LookupError,
    ArithmeticError,
    MemoryError,
    NotImplementedError,
    struct.error,
)


def one_line(text: str) -> str:
    """Error text for a one-line report: whitespace runs (newlines from library messages) become one space."""
    return " ".join(str(text).split())


def seconds(ns: int) -> float:
    """Integer ns -> s, computed as sec + nanosec * 1e-9 like a header stamp (ns * 1e-9 rounds differently)."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return sec + nanosec * 1e-9


# ns; float64 seconds near 1.7e9 s (epoch stamps) resolve 238 ns, so many integer ns map to one float.
# Index bounds are widened by this much and the exact decision is made on the float seconds.
BOUND_MARGIN_NS = 10_000


def ns_bound(t: float, side: int) -> int:
    """An integer ns bound around `t` s, BOUND_MARGIN_NS outside it (side -1: below, +1: above)."""
    sec = math.floor(t)
    return sec * 1_000_000_000 + round((t - sec) * 1e9) + side * BOUND_MARGIN_NS


# s; see the module doc. Far above any transport lag, and the lead a stamp may have on its log time (STAMP_LEAD_MAX).
CLOCK_OFFSET_MIN = 60.0
# Stamped types whose first messages sample the clock, how many of each kind: small messages first, and only a few
# point clouds (each a few MB to decode) when a log has nothing else. TFMessage: non-static, first transform's stamp.
_CLOCK_SAMPLES = (
    (("nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/Imu", "sensor_msgs/msg/NavSatFix"), 25),
    (("sensor_msgs/msg/LaserScan",), 9),
    (("sensor_msgs/msg/PointCloud2",), 3),
)


def _header_stamp_ns(obj: Any) -> int:
    """The header stamp of a decoded ROS message in ns (TFMessage: its first transform's), 0 when unset or absent."""
    transforms = getattr(obj, "transforms", None)
    header = transforms[0].header if transforms else getattr(obj, "header", None)
    stamp = getattr(header, "stamp", None)
    return 0 if stamp is None else round(stamp_from_ros(stamp) * 1e9)


Decode = Callable[[], Any]  # decodes one message's bytes into a ROS object; raises on bad bytes or schema


class LogReader:
    """Base of the format readers. Subclasses set `path`, `index` and implement `_decoded(...)`."""

    path: str
    index: LogIndex

    def __init__(self) -> None:
        # Topics whose type has no prism_loc dataclass -> their message count; never converted.
        self.unsupported_topics: dict[str, int] = {
            name: info.count for name, info in self.index.topics.items() if not is_supported(info.ros_type)
        }
        self.skipped: dict[str, int] = {}  # topic -> messages skipped because they could not be decoded or converted
        self.skip_reasons: dict[str, str] = {}  # topic -> the first such message's reason (topic, log time, what)
        # (topic, log ns, k-th message at that log ns) of each skipped message: reading a stretch of the log
        # twice (a seek, static_transforms) counts a bad message once.
        self._skipped_ids: set[tuple[str, int, int]] = set()
        self._dropped_ids: set[tuple[str, float, float]] = set()  # (topic, log time, stamp) of `drop`ped messages
        self.clock_offset_ns = 0  # log time - stamp clock (module doc); set by adopt_stamp_clock()

    @property
    def clock_offset(self) -> float:
        """s the log's own times run ahead of its header stamps' clock (0.0 for a log recorded as stamped)."""
        return self.clock_offset_ns * 1e-9

    def adopt_stamp_clock(self) -> None:
        """Measure the offset of the stamps' clock and, if it is a different clock, read the log on it (module doc).
        A file reader calls it once its index is built. Reads raw header stamps: a message the checks would refuse
        (a stamp far ahead of its log time) still says which clock the log was stamped on."""
        lags: list[int] = []
        for types, wanted in _CLOCK_SAMPLES:
            topics = [t for t, info in self.index.topics.items() if info.ros_type in types and t != "/tf_static"]
            if topics:
                lags = self._stamp_lags(topics, wanted)
            if lags:
                break
        if not lags:
            return
        offset = int(sorted(lags)[len(lags) // 2])
        if abs(offset) <= CLOCK_OFFSET_MIN * 1e9:
            return
        self.clock_offset_ns = offset
        index = self.index
        index.start, index.end = index.start - offset * 1e-9, index.end - offset * 1e-9
        side = "behind" if offset > 0 else "ahead of"
        index.notes.append(
            f"header stamps run {abs(offset) * 1e-9:.3f} s {side} the log times (a re-recorded log, or simulation "
            f"time logged on wall time): read on the stamps' clock, and the times shown are the stamps'"
        )

    def _stamp_lags(self, topics: list[str], wanted: int) -> list[int]:
        """log time - header stamp (ns) of the first `wanted` messages on `topics` with a set stamp."""
        lags: list[int] = []
        messages = self._decoded(topics, None, None)
        try:
            for _, log_ns, decode in messages:
                try:
                    stamp_ns = _header_stamp_ns(decode())
                except Exception:  # a bad message is the replay's to skip and count, not the clock's
                    continue
                if stamp_ns:
                    lags.append(log_ns - stamp_ns)
                if len(lags) >= wanted:
                    break
        except UserError:
            pass  # a broken stretch of file: opening still works from the index, and reading it names the damage
        finally:
            close = getattr(messages, "close", None)
            if close is not None:
                close()
        return lags

    # -- to implement -------------------------------------------------------------------------
    def _decoded(
        self, topics: list[str], start_ns: int | None, end_ns: int | None
    ) -> Iterator[tuple[str, int, Decode]]:
        """(topic, log_time ns, decode) in log-time order, start_ns <= log_time < end_ns.

        `decode()` returns the ROS object of that one message; whatever it raises for that message (see
        MESSAGE_ERRORS, BadMessage for a message of the wrong type) skips it. A file that cannot be read
        on is a UserError raised by the iterator itself.
        """
        raise NotImplementedError

    def _raw_log_times(self, topics: list[str]) -> Iterator[tuple[str, int]]:
        """(topic, log_time ns) of every message on `topics`, without decoding; any order."""
        for topic, log_ns, _ in self._decoded(topics, None, None):
            yield topic, log_ns

    def close(self) -> None:
        pass

    # -- shared ---------------------------------------------------------------------------------
    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def messages(
        self, topics: list[str] | None = None, start: float | None = None, end: float | None = None
    ) -> Iterator[LogMessage]:
        """Converted messages in log-time order with start <= log_time < end (s).

        topics=None yields every supported topic; naming an unsupported or missing topic is a UserError.
        """
        if isinstance(topics, str):
            topics = [topics]
        if topics is None:
            wanted = [t for t in self.index.topics if t not in self.unsupported_topics]
        else:
            for topic in topics:
                info = self._topic(topic)
                if topic in self.unsupported_topics:
                    raise UserError(f"{self.path}: topic {topic} has type {info.ros_type}, which prism_loc cannot read")
            wanted = list(dict.fromkeys(topics))
        if not wanted:
            return
        if start is not None and end is not None and start >= end:
            return  # an empty range (the readers refuse start > end)
        offset = self.clock_offset_ns
        start_ns = None if start is None else ns_bound(start, -1) + offset
        end_ns = None if end is None else ns_bound(end, +1) + offset
        seen_at: dict[tuple[str, int], int] = {}  # (topic, log ns) -> messages met there in this pass
        for topic, file_ns, decode in self._decoded(wanted, start_ns, end_ns):
            log_ns = file_ns - offset
            log_time = seconds(log_ns)
            if (start is not None and log_time < start) or (end is not None and log_time >= end):
                continue  # the ns bounds are wider than the float bounds; decide in seconds
            k = seen_at.get((topic, log_ns), 0)
            seen_at[(topic, log_ns)] = k + 1
            message = self.convert(topic, log_ns, k, decode)
            if message is not None:
                yield message

    def convert(self, topic: str, log_ns: int, k: int, decode: Decode) -> LogMessage | None:
        """The `k`-th message on `topic` at `log_ns` as a LogMessage, or None: skipped and counted (module doc)."""
        ros_type = self.index.topics[topic].ros_type
        log_time = seconds(log_ns)
        try:
            msg = from_ros(ros_type, decode(), topic=topic, log_time=log_time)
        except MESSAGE_ERRORS as exc:
            self._skip(topic, log_ns, k, exc)
            return None
        return LogMessage(topic, ros_type, log_time, msg)

    def _skip(self, topic: str, log_ns: int, k: int, exc: BaseException) -> None:
        if (topic, log_ns, k) in self._skipped_ids:
            return
        self._skipped_ids.add((topic, log_ns, k))
        self.skipped[topic] = self.skipped.get(topic, 0) + 1
        if topic not in self.skip_reasons:
            what = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
            ros_type = self.index.topics[topic].ros_type
            self.skip_reasons[topic] = one_line(
                f"{topic} at log time {seconds(log_ns):.9f} s: not a usable {ros_type} ({what})"
            )

    def drop(self, message: LogMessage, stamp: float, why: str) -> None:
        """Count `message` (stamp `stamp` s) as skipped because of its place in the log, not its bytes: a replay in
        stamp order drops what comes too late (`why` says how late); counted once however often it is replayed."""
        key = (message.topic, message.log_time, stamp)
        if key in self._dropped_ids:
            return
        self._dropped_ids.add(key)
        self.skipped[message.topic] = self.skipped.get(message.topic, 0) + 1
        self.skip_reasons.setdefault(
            message.topic, one_line(f"{message.topic} at log time {message.log_time:.9f} s: stamp {stamp:.3f} s {why}")
        )

    def skipped_summary(self) -> list[str]:
        """One line per topic with skipped messages: "/scan: 3 messages skipped (first: ...)"."""
        return [
            f"{topic}: {n} message{'s' if n != 1 else ''} skipped (first: {self.skip_reasons[topic]})"
            for topic, n in self.skipped.items()
        ]

    def topic_times(self) -> dict[str, tuple[float, float]]:
        """Topic -> (first, last) log time in s (on the stamps' clock, as the index), for topics with messages."""
        offset = self.clock_offset
        return {topic: (lo - offset, hi - offset) for topic, (lo, hi) in self._file_topic_times().items()}

    def _file_topic_times(self) -> dict[str, tuple[float, float]]:
        """topic_times() as the file has them. Base: scans log times without decoding; a reader whose format indexes
        per-topic times overrides it."""
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for topic, log_ns in self._raw_log_times(list(self.index.topics)):
            if topic not in first or log_ns < first[topic]:
                first[topic] = log_ns
            if topic not in last or log_ns > last[topic]:
                last[topic] = log_ns
        return {topic: (seconds(first[topic]), seconds(last[topic])) for topic in first}

    def _topic(self, name: str) -> TopicInfo:
        info = self.index.topics.get(name)
        if info is None:
            have = ", ".join(sorted(self.index.topics)) or "none"
            raise UserError(f"{self.path}: no topic {name} in this log (topics: {have})")
        return info

    def find_topic(self, ros_type: str, name: str | None = None) -> str | None:
        """The topic to read `ros_type` from: `name` if given (checked), else the conventional or first one."""
        ros_type = normalize_ros_type(ros_type)
        if name is not None:
            info = self._topic(name)
            if info.ros_type != ros_type:
                raise UserError(f"{self.path}: topic {name} is {info.ros_type}, expected {ros_type}")
            return name
        candidates = [t for t, info in self.index.topics.items() if info.ros_type == ros_type]
        for conventional in CONVENTIONAL_TOPICS:
            if conventional in candidates:
                return conventional
        return candidates[0] if candidates else None

    def static_transforms(self) -> list[Transform]:
        """Every transform on /tf_static, in log order: the latched TF a consumer starting mid-log needs."""
        info = self.index.topics.get("/tf_static")
        if info is None or info.ros_type != "tf2_msgs/msg/TFMessage":
            return []
        return [t for message in self.messages(["/tf_static"]) for t in message.msg.transforms]

"""`--record-to FILE`: the live stream written to a ROS 2 MCAP as it arrives, so the session replays exactly.

Each message is written as it came off the socket, before the queue (so what the estimator had to drop is in
the recording): its CDR bytes unchanged, its log time the server's, its channel's ros2msg schema as advertised.
Replaying the file (studio `--log`, `evaluate`) feeds the same bytes in the same order to the same readers; a seed
the user gave in the page is written too (`write_own`), at the log time of the last message the estimator had
taken before it (`processed_through`), so the replay re-seeds where the live run did. The
summary is written by `close()`: a recording whose process was killed has none and is refused as truncated.
"""

from __future__ import annotations

import threading
from pathlib import Path

from mcap.writer import CompressionType, Writer

from prism_loc.errors import UserError
from prism_loc.io.mcap_writer import qos_profile_yaml
from prism_loc.live.protocol import ChannelInfo
from prism_loc.live.stream import RawMessage

OWN_CHANNEL_ID = -1  # the ChannelInfo id of what we wrote ourselves (no server channel has it)


def check_record_path(path: str | Path) -> Path:
    """The file `--record-to` names: a new .mcap in an existing folder (an existing file is never overwritten)."""
    p = Path(path)
    if p.suffix.lower() != ".mcap":
        raise UserError(f"--record-to {p}: expected a file name ending in .mcap")
    if p.exists():
        raise UserError(f"--record-to {p}: the file exists; name a new one (recordings are never overwritten)")
    if not p.parent.is_dir():
        raise UserError(f"--record-to {p}: the folder {p.parent} does not exist")
    return p


class LiveRecorder:
    """`write(raw)` from the client's thread, `close()` once at the end; `counts` messages per topic."""

    def __init__(self, path: str | Path) -> None:
        self.path = check_record_path(path)
        self._file = open(self.path, "xb")  # x: never overwrite, even if the file appeared since the check
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="prism_loc live recorder (mcap-python)")
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[tuple[str, int, str], int] = {}  # (topic, schema id, encoding) -> channel id
        self._sequence = 0
        self._processed_ns = 0
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def write(self, raw: RawMessage) -> None:
        channel = raw.channel
        with self._lock:
            if self._file.closed:
                return
            key = (channel.schema_name, channel.schema_encoding, channel.schema)
            schema_id = self._schemas.get(key)
            if schema_id is None:
                schema_id = self._schemas[key] = self._writer.register_schema(*key)
            ckey = (channel.topic, schema_id, channel.encoding)
            channel_id = self._channels.get(ckey)
            if channel_id is None:
                metadata = {"offered_qos_profiles": qos_profile_yaml(channel.topic)}
                channel_id = self._channels[ckey] = self._writer.register_channel(
                    channel.topic, channel.encoding, schema_id, metadata
                )
            self._sequence += 1
            log_ns = raw.log_ns if raw.log_ns >= 0 else self._processed_ns
            self._writer.add_message(channel_id, log_ns, raw.data, log_ns, self._sequence)
            self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1

    def processed_through(self, log_time: float) -> None:
        """The estimator has taken the message logged at `log_time` (s): a seed from now on is logged there."""
        self._processed_ns = max(self._processed_ns, round(log_time * 1e9))

    def write_own(self, topic: str, schema_name: str, schema: str, payload: bytes) -> None:
        """A message we sent (the user's seed), logged at the log time of the last message the estimator took."""
        channel = ChannelInfo(OWN_CHANNEL_ID, topic, "cdr", schema_name, schema.encode(), "ros2msg")
        self.write(RawMessage(channel, -1, payload))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._writer.finish()
                self._file.close()

"""A real Foxglove WebSocket server for the live tests: foxglove-sdk's, serving a slice of a bundled sample.

`write_slice(log, out, seconds)` copies the first `seconds` of an MCAP (raw CDR bytes, ros2msg schemas, log
times) to a new file: the reference a live run is compared with. `SliceServer(path)` advertises each topic of
that file with its ROS 2 schema and "cdr" encoding; once a client subscribes it sends the messages at their
recorded pace (log time differences as wall time), with their log times. What clients publish (clientPublish)
is kept in `received` as (topic, schema name, bytes), the schemas they advertised in `client_schemas`.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

foxglove = pytest.importorskip("foxglove", reason="the live tests need foxglove-sdk (pip install -e '.[test]')")


def read_raw(path: str | Path) -> list[tuple[str, str, bytes, int, bytes]]:
    """(topic, schema name, schema text, log ns, data) of every message, in log-time order."""
    with open(path, "rb") as f:
        return [
            (channel.topic, schema.name, schema.data, message.log_time, message.data)
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True)
        ]


def write_slice(log: str | Path, out: str | Path, seconds: float, skip: float = 0.0) -> Path:
    """The messages of `log` logged in [start + skip, start + skip + seconds] as a new MCAP (/tf_static kept)."""
    rows = read_raw(log)
    begin = rows[0][3] + int(skip * 1e9)
    end = begin + int(seconds * 1e9)
    with open(out, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="prism_loc tests")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, name, text, log_ns, data in rows:
            if log_ns > end:
                break
            if log_ns < begin and topic != "/tf_static":
                continue
            if name not in schemas:
                schemas[name] = writer.register_schema(name, "ros2msg", text)
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "cdr", schemas[name])
            writer.add_message(channels[topic], log_ns, data, log_ns)
        writer.finish()
    return Path(out)


class SliceServer:
    """foxglove-sdk server on a free port of 127.0.0.1; `url`; `stop()`. `port` to reuse one (a restart)."""

    def __init__(self, path: str | Path, port: int = 0, client_publish: bool = True, pace: float = 1.0) -> None:
        from foxglove import Channel, Context, Schema
        from foxglove.websocket import Capability

        self.rows = read_raw(path)
        self.pace = pace
        self.context = Context()
        self.channels = {}
        for topic, name, text, _, _ in self.rows:
            if topic not in self.channels:
                schema = Schema(name=name, encoding="ros2msg", data=text)
                self.channels[topic] = Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
        self.subscribed: set[str] = set()
        self.received: list[tuple[str, str, bytes]] = []
        self._client_channels: dict[int, tuple[str, str]] = {}
        self.client_schemas: dict[str, bytes] = {}  # topic -> the schema a client advertised it with
        self._first_subscription = threading.Event()
        self.sent = 0
        self.server = self._start(port, [Capability.ClientPublish] if client_publish else [])
        self.url = f"ws://127.0.0.1:{self.server.port}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _start(self, port: int, capabilities: list) -> Any:
        """A restart on a given port retries its bind for up to 10 s: the stopped server's runtime releases the port
        after `stop()` returns, later on a loaded machine (CI saw "Address already in use")."""
        deadline = time.monotonic() + 10.0
        while True:
            try:
                return foxglove.start_server(
                    host="127.0.0.1",
                    port=port,
                    context=self.context,
                    capabilities=capabilities,
                    supported_encodings=["cdr"],
                    server_listener=self,
                )
            except RuntimeError as exc:
                if port == 0 or "Address already in use" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    # the ServerListener protocol (foxglove.websocket.ServerListener)
    def on_subscribe(self, client, channel) -> None:
        self.subscribed.add(channel.topic)
        self._first_subscription.set()

    def on_unsubscribe(self, client, channel) -> None:
        self.subscribed.discard(channel.topic)

    def on_client_advertise(self, client, channel) -> None:
        self._client_channels[channel.id] = (channel.topic, channel.schema_name)
        self.client_schemas[channel.topic] = bytes(channel.schema or b"")

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        pass

    def on_message_data(self, client, client_channel_id, data) -> None:
        topic, schema_name = self._client_channels.get(client_channel_id, ("?", "?"))
        self.received.append((topic, schema_name, bytes(data)))

    def _serve(self) -> None:
        if not self._first_subscription.wait(30.0):
            return
        time.sleep(0.3)  # the client subscribes all its topics in one request: let the server take them all
        t0_wall, t0_log = time.monotonic(), self.rows[0][3]
        for topic, _, _, log_ns, data in self.rows:
            delay = t0_wall + (log_ns - t0_log) * 1e-9 / self.pace - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            self.channels[topic].log(data, log_time=log_ns)
            self.sent += 1

    def wait_served(self, timeout: float = 60.0) -> None:
        self._thread.join(timeout)

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
        for channel in self.channels.values():
            channel.close()

"""What a robot's server may send that must never stop a live session: a schema that fails to parse, messages of
the wrong size, a flood, frames that break the protocol. Each is skipped or dropped and counted with its reason;
the session goes on. Against foxglove-sdk's server (and, for frames no real server sends, a bare websockets one);
no pacing, under 3 s each."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from pathlib import Path

import pytest
from live_server import foxglove, read_raw
from polling import wait_until

from prism_loc.live import protocol as wire
from prism_loc.live.client import FoxgloveClient
from prism_loc.live.reader import LiveLogReader
from prism_loc.live.session import open_live
from prism_loc.live.stream import LiveStream, RawMessage

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "maps/sample/drive.mcap"
MAP = str(ROOT / "maps/sample/map.yaml")


def channel(topic: str = "/odom", cid: int = 1) -> wire.ChannelInfo:
    return wire.ChannelInfo(cid, topic, "cdr", "nav_msgs/msg/Odometry", b"", "ros2msg")


def test_a_flood_keeps_the_newest_messages_and_counts_the_dropped_per_topic():
    stream = LiveStream(max_messages=10, max_bytes=10_000)
    for k in range(100):
        stream.put(RawMessage(channel("/odom" if k % 2 else "/scan"), k, b"x" * 8))
    assert [m.log_ns for m in stream.waiting()] == list(range(90, 100))
    assert stream.dropped() == {"/scan": 45, "/odom": 45}
    reader = LiveLogReader("ws://robot:8765", [channel("/odom", 1), channel("/scan", 2)], stream)
    # the session's reader reports the drops as skipped messages, with why; the message it takes (8 bytes of "x",
    # no Odometry) is skipped as unusable on top
    assert reader.poll(0.0) is None
    assert reader.skipped == {"/scan": 46, "/odom": 45}
    assert "the estimator fell behind" in reader.skip_reasons["/odom"]
    by_bytes = LiveStream(max_messages=100, max_bytes=1000)
    for k in range(10):
        by_bytes.put(RawMessage(channel(), k, b"x" * 300))
    assert [m.log_ns for m in by_bytes.waiting()] == [7, 8, 9]  # 900 bytes fit in 1000, a fourth would not
    assert by_bytes.get().log_ns == 7 and by_bytes.get(timeout=0.0).log_ns == 8


def test_frames_that_break_the_protocol_are_refused_one_by_one():
    with pytest.raises(wire.ProtocolError, match="of 5 bytes"):
        wire.parse_binary(b"\x01\x00\x00\x00\x00")
    with pytest.raises(wire.ProtocolError, match="unknown opcode 7"):
        wire.parse_binary(b"\x07abc")
    with pytest.raises(wire.ProtocolError, match="not JSON"):
        wire.parse_text("{nope")
    good = {"id": 3, "topic": "/scan", "encoding": "cdr", "schemaName": "sensor_msgs/msg/LaserScan", "schema": "x"}
    channels, problems = wire.parse_channels({"channels": [good, {"id": -1, "topic": "/a"}, {"id": 4}, "x"]})
    assert [c.topic for c in channels] == ["/scan"]
    assert problems == [
        "advertise: channel id -1 is not a uint32",
        "advertise: channel 4 has no topic",
        "advertise: a channel that is not an object",
    ]
    kind, sub, log_ns, payload = wire.parse_binary(struct.pack("<BIQ", 1, 9, 123) + b"cdr")
    assert (kind, sub, log_ns, bytes(payload)) == ("message", 9, 123, b"cdr")


def sample_schemas() -> dict[str, tuple[str, bytes, list[tuple[int, bytes]]]]:
    """topic -> (schema name, schema text, [(log ns, data)]) of the 2D sample."""
    out: dict = {}
    for topic, name, text, log_ns, data in read_raw(SAMPLE):
        out.setdefault(topic, (name, text, []))[2].append((log_ns, data))
    return out


def test_a_bad_schema_and_messages_of_the_wrong_size_are_skipped_and_counted_and_the_session_goes_on():
    from foxglove import Channel, Context, Schema

    sample = sample_schemas()
    context = Context()
    server = foxglove.start_server(host="127.0.0.1", port=0, context=context, supported_encodings=["cdr"])

    def advertise(topic: str, text: bytes | None = None) -> Channel:
        name, sample_text, _ = sample[topic]
        schema = Schema(name=name, encoding="ros2msg", data=sample_text if text is None else text)
        return Channel(topic, schema=schema, message_encoding="cdr", context=context)

    channels = {
        "/tf_static": advertise("/tf_static"),
        "/odom": advertise("/odom"),
        "/scan": advertise("/scan", b"float32[ ranges\nthis is @@ not a msg definition"),  # fails to parse
    }
    try:
        stream = LiveStream()

        def send_when_subscribed() -> None:
            wait_until(lambda: channels["/scan"].has_sinks() and channels["/odom"].has_sinks(), 10, "subscribers")
            for log_ns, data in sample["/tf_static"][2]:
                channels["/tf_static"].log(data, log_time=log_ns)
            odom = sample["/odom"][2]
            for log_ns, data in odom[:3]:
                channels["/odom"].log(data[: len(data) // 2], log_time=log_ns)  # cut short: the wrong size
            for log_ns, data in sample["/scan"][2][:2]:
                channels["/scan"].log(data, log_time=log_ns)
            for log_ns, data in odom[3:40]:
                channels["/odom"].log(data, log_time=log_ns)

        threading.Thread(target=send_when_subscribed, daemon=True).start()
        session = open_live(f"ws://127.0.0.1:{server.port}", MAP, stream=stream)
        wait_until(lambda: session.step() and session.counts["/odom"] >= 30, timeout=10, what="the good /odom")
        session.close()
    finally:
        server.stop()
    skipped = session.skipped_messages()
    assert skipped["per_topic"] == {"/odom": 3, "/scan": 2}
    assert "cannot be parsed" in skipped["reasons"]["/scan"]
    assert "not a usable nav_msgs/msg/Odometry" in skipped["reasons"]["/odom"]


class BrokenServer:
    """A bare websockets server that speaks the protocol badly, then well: what no real server sends."""

    def __init__(self) -> None:
        self.port = 0
        self._ready = threading.Event()
        self._loop = asyncio.new_event_loop()
        threading.Thread(target=self._main, daemon=True).start()
        self._ready.wait(10)

    def _main(self) -> None:
        import websockets

        async def handler(ws) -> None:
            await ws.send(json.dumps({"op": "serverInfo", "name": "broken", "capabilities": "all of them"}))
            await ws.send("{not json")
            bad = {"id": "seven", "topic": "/x"}
            good = {"id": 5, "topic": "/odom", "encoding": "cdr", "schemaName": "nav_msgs/msg/Odometry", "schema": ""}
            await ws.send(json.dumps({"op": "advertise", "channels": [bad, good]}))
            request = json.loads(await ws.recv())
            sid = request["subscriptions"][0]["id"]
            await ws.send(b"\x01\x00")  # a Message Data frame cut short
            await ws.send(b"\x09")  # an unknown opcode
            await ws.send(struct.pack("<BIQ", 1, sid, 42) + b"payload")
            await asyncio.sleep(5)

        async def serve() -> None:
            async with websockets.serve(handler, "127.0.0.1", 0, subprotocols=[wire.SUBPROTOCOLS[0]]) as server:
                self.port = server.sockets[0].getsockname()[1]
                self._ready.set()
                await asyncio.sleep(30)

        self._loop.run_until_complete(serve())


def test_frames_that_break_the_protocol_are_counted_and_the_good_ones_still_arrive():
    server = BrokenServer()
    got: list[RawMessage] = []
    client = FoxgloveClient(f"ws://127.0.0.1:{server.port}", got.append).start()
    try:
        assert client.wait_advertised(5)
        client.subscribe_topics(["/odom"])
        wait_until(lambda: got, timeout=5, what="the good message")
    finally:
        client.close()
    assert (got[0].topic, got[0].log_ns, got[0].data) == ("/odom", 42, b"payload")
    assert client.bad_frames == 5
    assert client.problems == [
        "serverInfo: capabilities is not a list",
        "a text frame that is not JSON (JSONDecodeError)",
        "advertise: channel id 'seven' is not a uint32",
        "a Message Data frame of 2 bytes (its header alone is 13)",
        "a binary frame with unknown opcode 9",
    ]

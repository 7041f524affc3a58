"""The Foxglove WebSocket protocol as a client speaks it: frames in, frames out, checked (no sockets here).

Spec: foxglove/ws-protocol, docs/spec.md (`foxglove.websocket.v1`, what foxglove_bridge speaks); the foxglove-sdk
servers (0.30) speak the same frames under the subprotocol name `foxglove.sdk.v1`, so the client offers both.

Server -> client, text (JSON objects with an "op"): `serverInfo` (name, capabilities such as "clientPublish",
supportedEncodings), `advertise` (channels: id, topic, encoding "cdr", schemaName, schema, schemaEncoding
"ros2msg"), `unadvertise` (channelIds), `status` (level 0 info / 1 warning / 2 error, message).
Server -> client, binary: opcode 0x01 Message Data (uint32 subscription id, uint64 log time ns, payload, all
little-endian), 0x02 Time (uint64 ns).
Client -> server, text: `subscribe` (subscriptions: id, channelId), `unsubscribe`, `advertise` (client channels:
id, topic, encoding, schemaName, schema, schemaEncoding), `unadvertise`. Binary: 0x01 Client Message Data
(uint32 client channel id, payload).

Everything from the server is untrusted: a frame that is not what the spec says raises ProtocolError (one
frame, never the connection), a malformed channel in an advertise is left out with the reason.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from typing import Any

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA, TIME = 0x01, 0x02  # server binary opcodes
CLIENT_MESSAGE_DATA = 0x01  # client binary opcode
CLIENT_PUBLISH = "clientPublish"  # the serverInfo capability that lets a client advertise and publish
_MESSAGE_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time ns
_TIME = struct.Struct("<BQ")
_CLIENT_HEADER = struct.Struct("<BI")
MAX_ID = 2**32 - 1  # ids are uint32 on the wire
BINARY_SCHEMA_ENCODINGS = ("protobuf", "flatbuffer")  # their schema is base64 in JSON; ros2msg is plain text


class ProtocolError(ValueError):
    """A server frame that does not follow the protocol (its text says what was expected)."""


@dataclass(frozen=True)
class ChannelInfo:
    """One advertised server channel."""

    id: int
    topic: str
    encoding: str  # message encoding, "cdr" for ROS 2
    schema_name: str  # e.g. sensor_msgs/msg/LaserScan
    schema: bytes  # the ros2msg definition text (base64-decoded for binary schema encodings)
    schema_encoding: str  # "ros2msg" for ROS 2 (empty when the server gives none)


def parse_text(text: str | bytes) -> tuple[str, dict[str, Any]]:
    """(op, the whole object) of a server text frame."""
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"a text frame that is not JSON ({type(exc).__name__})") from exc
    if not isinstance(obj, dict) or not isinstance(obj.get("op"), str):
        raise ProtocolError('a text frame that is not a JSON object with an "op" string')
    return obj["op"], obj


def server_capabilities(info: dict[str, Any]) -> frozenset[str]:
    caps = info.get("capabilities", [])
    if not isinstance(caps, list):
        raise ProtocolError("serverInfo: capabilities is not a list")
    return frozenset(c for c in caps if isinstance(c, str))


def parse_channels(advertise: dict[str, Any]) -> tuple[list[ChannelInfo], list[str]]:
    """The well-formed channels of an `advertise`, and one line per channel left out (why)."""
    channels = advertise.get("channels")
    if not isinstance(channels, list):
        raise ProtocolError("advertise: channels is not a list")
    good: list[ChannelInfo] = []
    problems: list[str] = []
    for raw in channels:
        try:
            good.append(_channel(raw))
        except ProtocolError as exc:
            problems.append(str(exc))
    return good, problems


def _channel(raw: Any) -> ChannelInfo:
    if not isinstance(raw, dict):
        raise ProtocolError("advertise: a channel that is not an object")
    cid, topic = raw.get("id"), raw.get("topic")
    if not (isinstance(cid, int) and not isinstance(cid, bool) and 0 <= cid <= MAX_ID):
        raise ProtocolError(f"advertise: channel id {cid!r:.40} is not a uint32")
    if not (isinstance(topic, str) and topic):
        raise ProtocolError(f"advertise: channel {cid} has no topic")
    fields = {k: raw.get(k, "") for k in ("encoding", "schemaName", "schema", "schemaEncoding")}
    bad = [k for k, v in fields.items() if not isinstance(v, str)]
    if bad:
        raise ProtocolError(f"advertise: channel {cid} ({topic:.80}): {', '.join(bad)} not a string")
    schema = fields["schema"].encode("utf-8", "surrogatepass")
    if fields["schemaEncoding"] in BINARY_SCHEMA_ENCODINGS:
        try:
            schema = base64.b64decode(fields["schema"], validate=True)
        except ValueError as exc:
            raise ProtocolError(f"advertise: channel {cid} ({topic:.80}): schema is not base64") from exc
    return ChannelInfo(cid, topic, fields["encoding"], fields["schemaName"], schema, fields["schemaEncoding"])


def unadvertised_ids(unadvertise: dict[str, Any]) -> list[int]:
    ids = unadvertise.get("channelIds")
    if not isinstance(ids, list):
        raise ProtocolError("unadvertise: channelIds is not a list")
    return [i for i in ids if isinstance(i, int) and not isinstance(i, bool)]


def parse_binary(data: bytes) -> tuple[str, int, int, memoryview]:
    """("message", subscription id, log time ns, payload) or ("time", 0, ns, empty) of a server binary frame."""
    if not data:
        raise ProtocolError("an empty binary frame")
    if data[0] == MESSAGE_DATA:
        if len(data) < _MESSAGE_HEADER.size:
            raise ProtocolError(f"a Message Data frame of {len(data)} bytes (its header alone is 13)")
        _, subscription, log_ns = _MESSAGE_HEADER.unpack_from(data)
        return "message", subscription, log_ns, memoryview(data)[_MESSAGE_HEADER.size :]
    if data[0] == TIME:
        if len(data) != _TIME.size:
            raise ProtocolError(f"a Time frame of {len(data)} bytes, expected 9")
        return "time", 0, _TIME.unpack_from(data)[1], memoryview(b"")
    raise ProtocolError(f"a binary frame with unknown opcode {data[0]}")


def subscribe(pairs: list[tuple[int, int]]) -> str:
    """`subscribe` of (subscription id, channel id) pairs."""
    return json.dumps({"op": "subscribe", "subscriptions": [{"id": s, "channelId": c} for s, c in pairs]})


def unsubscribe(subscription_ids: list[int]) -> str:
    return json.dumps({"op": "unsubscribe", "subscriptionIds": list(subscription_ids)})


def client_advertise(channel_id: int, topic: str, schema_name: str, schema: str) -> str:
    """Advertise one client channel of ROS 2 CDR messages with their ros2msg definition."""
    channel = {
        "id": channel_id,
        "topic": topic,
        "encoding": "cdr",
        "schemaName": schema_name,
        "schema": schema,
        "schemaEncoding": "ros2msg",
    }
    return json.dumps({"op": "advertise", "channels": [channel]})


def client_message(channel_id: int, payload: bytes) -> bytes:
    return _CLIENT_HEADER.pack(CLIENT_MESSAGE_DATA, channel_id) + bytes(payload)

"""The compiled CDR decoder (prism_loc/io/cdr_decode.py) gives what mcap_ros2 gives, value for value and bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from prism_loc.io.cdr_decode import compile_decoder
from prism_loc.io.log_base import MESSAGE_ERRORS

ROOT = Path(__file__).resolve().parents[1]
PER_TOPIC = 20  # messages compared per topic of each sample: every type the converters read


def assert_same(fast, slow, where: str = "msg") -> None:
    """mcap_ros2 gives lists of Python numbers where the fast decoder gives numpy views: same values, same bits."""
    if isinstance(fast, np.ndarray):
        assert isinstance(slow, list), where
        expected = np.asarray(slow, dtype=fast.dtype)
        assert fast.shape == expected.shape and fast.tobytes() == expected.tobytes(), where
    elif hasattr(slow, "__slots__") and not isinstance(slow, str | bytes):
        assert sorted(fast.__slots__) == sorted(slow.__slots__), where
        for name in slow.__slots__:
            assert_same(getattr(fast, name), getattr(slow, name), f"{where}.{name}")
    elif isinstance(slow, list):
        assert isinstance(fast, list) and len(fast) == len(slow), where
        for i, (a, b) in enumerate(zip(fast, slow, strict=True)):
            assert_same(a, b, f"{where}[{i}]")
    else:
        assert type(fast) is type(slow) and fast == slow, (where, fast, slow)


def pairs(schema):
    slow = DecoderFactory().decoder_for("cdr", schema)
    return compile_decoder(schema.name, schema.data.decode(), slow), slow


@pytest.mark.parametrize("log", ["maps/sample/drive.mcap", "maps/sample3d/drive.mcap"])
def test_same_objects_as_mcap_ros2_on_the_samples(log: str) -> None:
    decoders, seen = {}, {}
    with open(ROOT / log, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if seen.setdefault(channel.topic, 0) >= PER_TOPIC:
                continue
            seen[channel.topic] += 1
            fast, slow = decoders.setdefault(schema.id, pairs(schema))
            assert_same(fast(message.data), slow(message.data), f"{channel.topic} {message.log_time}")
    assert len(decoders) >= 6  # scans or clouds, odometry, tf, poses, the map or the IMU: every converter's type


# Every kind of field the compiler treats apart: fixed-layout runs with padding (uint8 then float64), bool,
# empty and non-empty sequences (an empty one is not aligned), fixed arrays, strings of length 0 / 1 / n, string
# arrays, nested messages inline and in arrays, uint8[] as bytes, and an empty message (one pad byte).
SCHEMA = """uint8 a
float64 b
bool flag
int16[] shorts
float64[] empty
float32[3] fixed
string s
string t
string[] names
uint8[] raw
pkg/Inner[] inners
pkg/Inner one
pkg/Empty nothing
int8 last
================================================================================
MSG: pkg/Inner
uint16 u
float64[] values
bool[] bits
================================================================================
MSG: pkg/Empty
"""


def inner(u: int, values: list[float], bits: list[bool]) -> dict:
    return {"u": u, "values": values, "bits": bits}


MESSAGES = [
    {
        "a": 7, "b": 1.5, "flag": True, "shorts": [-3, 4, 5], "empty": [], "fixed": [0.1, 0.2, 0.3], "s": "",
        "t": "x", "names": ["odom", "", "base_link"], "raw": b"\x00\x01\xff",
        "inners": [inner(1, [2.5], [True, False]), inner(2, [], [])], "one": inner(9, [1e300, -0.0], [False]),
        "nothing": {}, "last": -1,
    },
    {
        "a": 0, "b": -2.0, "flag": False, "shorts": [], "empty": [3.0], "fixed": [0, 0, 0], "s": "map",
        "t": "", "names": [], "raw": b"", "inners": [], "one": inner(0, [], []), "nothing": {}, "last": 5,
    },
]  # fmt: skip


class Schema:
    id, name, encoding, data = 1, "pkg/Test", "ros2msg", SCHEMA.encode()


def test_every_field_kind_and_cut_short_bytes() -> None:
    encode = serialize_dynamic("pkg/Test", SCHEMA)["pkg/Test"]
    fast, slow = pairs(Schema)
    for message in MESSAGES:
        data = encode(message)
        assert_same(fast(data), slow(data))
        # Cut short anywhere: both refuse it (an error the reader skips the message for) or both read the same.
        for end in range(len(data)):
            outcomes = []
            for decode in (fast, slow):
                try:
                    outcomes.append(decode(data[:end]))
                except MESSAGE_ERRORS:
                    outcomes.append(None)
            assert (outcomes[0] is None) == (outcomes[1] is None), end
            if outcomes[0] is not None:
                assert_same(*outcomes)


def test_big_endian_goes_to_mcap_ros2() -> None:
    calls = []
    decode = compile_decoder("pkg/Test", SCHEMA, lambda data: calls.append(data) or "fallback")
    data = bytearray(serialize_dynamic("pkg/Test", SCHEMA)["pkg/Test"](MESSAGES[0]))
    data[1] = 0  # CDR_BE
    assert decode(bytes(data)) == "fallback" and calls == [bytes(data)]
    assert decode(b"\x00") == "fallback"  # shorter than the header: mcap_ros2 says why

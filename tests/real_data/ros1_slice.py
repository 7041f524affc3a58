"""The first seconds of a ROS 1 bag as a bag of its own: the same connections (message definitions, digests,
latching) and the same message bytes, so a test can open a real robot's bag without replaying all of it."""

from __future__ import annotations

from pathlib import Path

from rosbags.rosbag1 import Reader, Writer


def slice_ros1_bag(source: Path, out: Path, seconds: float) -> Path:
    """`out`: the messages of `source` logged within `seconds` of its first one, in log order, every topic."""
    with Reader(source) as reader, Writer(out) as writer:
        end = reader.start_time + round(seconds * 1e9)
        connections = {}
        for connection in reader.connections:
            connections[connection.id] = writer.add_connection(
                connection.topic,
                connection.msgtype,
                msgdef=connection.msgdef.data,
                md5sum=connection.digest,
                callerid=connection.ext.callerid,
                latching=connection.ext.latching,
            )
        for connection, stamp, data in reader.messages():
            if stamp > end:
                break
            writer.write(connections[connection.id], stamp, data)
    return out

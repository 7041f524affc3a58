"""What the studio sends back to the robot, as ROS 2 messages over the client's `clientPublish` channels.

- /initialpose (geometry_msgs/PoseWithCovarianceStamped, global frame) when the user seeds in the page: the
  robot's own AMCL / localization re-seeds from it, as it does from RViz's "2D Pose Estimate";
- with `--publish` only: our estimate on /prism_loc/amcl_pose (the same type, at every filter update; its own
  name, so it never mixes with the robot's /amcl_pose) and our status on /diagnostics (diagnostic_msgs/
  DiagnosticArray, 1 Hz of message time, the status the diagnostics panel shows).
A server that does not offer clientPublish gets nothing; `publish` then says False, and the page says so.

A seed is also written to the `--record-to` recording (where the stream stood when it came), so that replaying the
file re-seeds there as the live run did, and its bytes are kept: when the robot serves our own /initialpose back
(foxglove_bridge advertises the topic once we publish on it), `is_own_seed` tells the echo from a robot's seed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from prism_loc import messages as m
from prism_loc.backend import PLANAR_ROWS, full_pose
from prism_loc.geometry import quaternion_from_rpy
from prism_loc.io.cdr_encode import Ros2Encoder
from prism_loc.io.ros_dicts import ROS_TYPE_OF, diagnostic_array_dict, to_ros_dict

INITIAL_POSE_TOPIC = "/initialpose"
POSE_TOPIC = "/prism_loc/amcl_pose"
DIAGNOSTICS_TOPIC = "/diagnostics"
POSE_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
DIAGNOSTICS_PERIOD_S = 1.0


def initial_pose_message(pose: np.ndarray, covariance: np.ndarray, stamp: float, frame_id: str) -> Any:
    """PoseWithCovarianceStamped of a seed: pose (3,) x y yaw or (6,) x y z roll pitch yaw, covariance 3 x 3
    (x y yaw: placed in its rows of the 6 x 6, as nav2's "2D Pose Estimate" does) or 6 x 6 (ROS order)."""
    pose = np.asarray(pose, dtype=float).reshape(-1)
    if len(pose) == 3:
        pose = np.array([pose[0], pose[1], 0.0, 0.0, 0.0, pose[2]])
    covariance = np.asarray(covariance, dtype=float)
    full = np.zeros((6, 6))
    if covariance.size == 9:
        full[np.ix_(PLANAR_ROWS, PLANAR_ROWS)] = covariance.reshape(3, 3)
    else:
        full = covariance.reshape(6, 6).copy()
    orientation = quaternion_from_rpy(*pose[3:])
    return m.PoseWithCovarianceStamped(float(stamp), frame_id, pose[:3].copy(), orientation, full)


class LivePublisher:
    """Encodes and sends through `client` (a `FoxgloveClient`); `results=True` is `--publish`."""

    def __init__(self, client: Any, results: bool = False, recorder: Any = None) -> None:
        self.client = client
        self.results = results
        self.recorder = recorder  # a LiveRecorder (`--record-to`) or None
        self.encoder = Ros2Encoder()
        self.sent: dict[str, int] = {}
        self._own_seeds: set[bytes] = set()
        self._next_tick = -math.inf

    def encode(self, msg: Any) -> tuple[str, bytes]:
        """(ros type, CDR bytes) of a prism_loc.messages dataclass or a (ros_type, dict)."""
        ros_type, value = msg if isinstance(msg, tuple) else (ROS_TYPE_OF[type(msg)], to_ros_dict(msg))
        return ros_type, self.encoder.serialize(ros_type, value)

    def send(self, topic: str, msg: Any) -> bool:
        """One message (a prism_loc.messages dataclass or (ros_type, dict)); True when it went out."""
        return self._send(topic, *self.encode(msg))

    def _send(self, topic: str, ros_type: str, payload: bytes) -> bool:
        ok = self.client.publish(topic, ros_type, self.encoder.msgdef(ros_type), payload)
        if ok:
            self.sent[topic] = self.sent.get(topic, 0) + 1
        return ok

    def initial_pose(self, pose: np.ndarray, covariance: np.ndarray, stamp: float, frame_id: str) -> bool:
        """The user's seed: into the recording (sent or not: our estimator took it), then to the robot."""
        ros_type, payload = self.encode(initial_pose_message(pose, covariance, stamp, frame_id))
        self._own_seeds.add(payload)
        if self.recorder is not None:
            self.recorder.write_own(INITIAL_POSE_TOPIC, ros_type, self.encoder.msgdef(ros_type), payload)
        return self._send(INITIAL_POSE_TOPIC, ros_type, payload)

    def is_own_seed(self, topic: str, payload: bytes) -> bool:
        """An /initialpose the robot serves back with the very bytes of a seed we sent: our echo, not its seed."""
        return topic == INITIAL_POSE_TOPIC and payload in self._own_seeds

    def after_step(self, session: Any, result: Any) -> None:
        """`--publish`: the estimate after each filter update, the status once per second of message time."""
        if not self.results or result is None:
            return
        frame_id = getattr(session.params_in_effect, "global_frame_id", "map")
        update = result.update
        if update is not None:
            position, orientation, covariance = full_pose(
                update.pose, update.covariance, update.position, update.orientation, update.pose_covariance
            )
            self.send(
                POSE_TOPIC, m.PoseWithCovarianceStamped(update.stamp, frame_id, position, orientation, covariance)
            )
        if result.stamp >= self._next_tick:
            self._next_tick = math.floor(result.stamp) + DIAGNOSTICS_PERIOD_S
            status = session.diagnostics(result.stamp)
            array = diagnostic_array_dict(result.stamp, status.name, status.level, status.message, status.values)
            self.send(DIAGNOSTICS_TOPIC, (DIAGNOSTICS_TYPE, array))

"""Which topics of a log feed a session's backend, in which role (`replay.topics.ROLES`), and what each
role does with a message.

Topics are found by message type unless named (by the caller, or by nav2's `scan_topic` / `map_topic` in the
params); a backend reads only the sensors it declares, so an IMU topic costs a laser backend nothing. The map is
the one given or the log's first OccupancyGrid; odometry is the odom -> base_link the log carries (a backend that
publishes map -> base_link itself also runs without). `SessionInputs.feed` hands a message to the estimator by
role and records what the session keeps of it (`record.ReplayRecord`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from prism_loc.backend import UpdateResult, published_map_to_odom
from prism_loc.backends import BackendSpec
from prism_loc.errors import UserError
from prism_loc.evaluation.reference import planar_pose_of, pose_of
from prism_loc.io.replay import LogMessage
from prism_loc.maps.grid_message import grid_from_message
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.replay.record import ReplayRecord
from prism_loc.replay.timeline import LOG_POSE_OVERRIDDEN, Event, user_seeded_before
from prism_loc.replay.topics import ROLES, OdometrySource, find_odometry, resolve_topics, topics_from_params

UPDATE_ROLES = ("scan", "points", "gnss")  # inputs whose message may update the filter
SCAN_ROLES = ("scan", "points")  # inputs that get a row in the trajectory
PLANAR = [0, 1, 5]  # x, y, yaw rows of a 6x6 pose covariance (x, y, z, roll, pitch, yaw)


@dataclass
class SessionInputs:
    topics: dict[str, str | None]  # role -> topic (None: the log has none)
    grid: OccupancyGrid | None  # None: a point-cloud backend that also runs without a map
    odometry: OdometrySource  # empty: the backend publishes map -> base_link itself (IMU + GNSS)
    roles: dict[str, list[str]]  # topic -> the roles it feeds, in the order they are dispatched

    def __post_init__(self) -> None:
        # topic -> (its roles, whether one may update the filter, whether one gets a trajectory row): asked at every
        # message, so decided once here rather than by two generators per message (issue 22)
        self._dispatch = {
            topic: (roles, any(r in UPDATE_ROLES for r in roles), any(r in SCAN_ROLES for r in roles))
            for topic, roles in self.roles.items()
        }

    def feed(
        self,
        message: LogMessage,
        stamp: float,
        estimator: Any,
        record: ReplayRecord,
        counts: Counter[str],
        events: list[Event],
    ) -> UpdateResult | None:
        """Hand `message` (header stamp `stamp`) to `estimator` in each of its topic's roles and keep in `record`
        the odometry, reference, seeds, scans and updates it brings; `counts` the messages per topic, the log
        poses a user's seed in `events` overrides and the sensor messages without an update. The update, if any."""
        msg = message.msg
        update = None
        counts[message.topic] += 1
        roles, updates, scans = self._dispatch[message.topic]
        for role in roles:
            if role in ("tf", "tf_static"):
                for transform in msg.transforms:
                    estimator.add_transform(transform, static=role == "tf_static")
                    if self.odometry.matches(transform):
                        record.odom.add(transform.stamp, planar_pose_of(transform))
            elif role == "odom":
                estimator.add_odometry(msg)
                if self.odometry.topic == message.topic:
                    record.odom.add(stamp, planar_pose_of(msg))
            elif role == "initialpose":
                if user_seeded_before(events, stamp):
                    counts[LOG_POSE_OVERRIDDEN] += 1
                    continue
                covariance = np.asarray(msg.covariance, dtype=float).reshape(6, 6)[np.ix_(PLANAR, PLANAR)]
                estimator.set_initial_pose(stamp, planar_pose_of(msg), covariance)
                record.record_map_to_odom(stamp, published_map_to_odom(estimator))
                record.seeds.add(stamp)
            elif role == "reference":
                record.reference.add(stamp, planar_pose_of(msg), *pose_of(msg))
            elif role == "scan":
                update = estimator.add_scan(msg)
            elif role == "points":
                update = estimator.add_point_cloud(msg)
            elif role == "imu":
                estimator.add_imu(msg)  # propagation only: a filter update comes with a scan or fix
            elif role == "gnss":
                update = estimator.add_gnss(msg)
        if updates:
            if scans:
                record.scans.add(stamp)  # a trajectory row per scan, not per GNSS fix
            if update is None:
                counts["sensor messages without update"] += 1
            else:
                record.record_update(update, published_map_to_odom(estimator))
        return update


def wire_inputs(
    reader: Any,
    log_path: str,
    spec: BackendSpec,
    params: Any,
    topics: dict[str, str] | None,
    grid: OccupancyGrid | None,
    use_log_initial_pose: bool,
) -> SessionInputs:
    """The topics, map and odometry `spec`'s backend reads from the log of `reader` (at `log_path`, for messages).

    Raises UserError when the log has no sensor the backend can update with, or lacks a map or odometry it needs."""
    resolved = resolve_inputs(reader.index, log_path, params, topics, map_given=grid is not None)
    sensors = [role for role in spec.inputs if resolved.get(role) is not None]
    if not any(role in UPDATE_ROLES for role in sensors):
        wanted = " or ".join(ROLES[role][0][0] for role in spec.inputs if role in UPDATE_ROLES)
        raise UserError(f"{log_path}: no {wanted} topic for backend {spec.name} to localize with")
    if grid is None and spec.map_kind == "point_cloud":
        if spec.map_required:
            raise UserError(f"backend {spec.name} needs a point-cloud map (.pcd); a log's /map is a 2D grid")
        # else this backend also runs without a map: grid stays None
    elif grid is None:
        grid = map_from_log(reader, resolved, log_path)
    odom_frame = getattr(params, "odom_frame_id", "odom")  # a backend's frame parameter, if it has one
    try:
        odometry = find_odometry(reader, resolved, log_path, odom_frame)
    except UserError:
        if spec.needs_odometry:
            raise
        odometry = OdometrySource()
    roles = input_roles(resolved, spec, use_log_initial_pose)
    return SessionInputs(topics=resolved, grid=grid, odometry=odometry, roles=roles)


def resolve_inputs(
    index: Any, log_path: str, params: Any, topics: dict[str, str] | None, map_given: bool
) -> dict[str, str | None]:
    """role -> topic (None: not there) in a `LogIndex`: named by the user (`topics`), by the params' topic
    parameters, else found by type (`replay.topics`). `map_given`: a map file, so the map topic is moot."""
    topics = dict(topics or {})
    skip = set(topics) | ({"map"} if map_given else set())
    named = {**topics_from_params(params, index, log_path, skip), **topics}
    return resolve_topics(index, named, log_path)


def input_roles(resolved: dict[str, str | None], spec: BackendSpec, use_log_initial_pose: bool) -> dict[str, list[str]]:
    """topic -> the roles it feeds `spec`'s backend, in dispatch order: the topics a session reads (a live
    source subscribes to exactly these)."""
    roles: dict[str, list[str]] = {}
    for role in ("tf_static", "tf", "odom", "initialpose", "reference", *spec.inputs):
        topic = resolved.get(role)
        if topic is not None and (role != "initialpose" or use_log_initial_pose):
            roles.setdefault(topic, []).append(role)
    return roles


def map_from_log(reader: Any, topics: dict[str, str | None], log_path: str) -> OccupancyGrid:
    """The map of the log's first usable message on the map topic."""
    topic = topics["map"]
    if topic is None:
        raise UserError(f"{log_path}: no map given and the log has no nav_msgs/msg/OccupancyGrid topic")
    for message in reader.messages([topic]):
        return grid_from_message(message.msg, topic=f"{log_path}: map topic {topic}")
    reason = getattr(reader, "skip_reasons", {}).get(topic)
    if reason:
        raise UserError(f"{log_path}: map topic {topic} has no usable message ({reason})")
    raise UserError(f"{log_path}: topic {topic} holds no message to take the map from")


def sensor_input(spec: BackendSpec, topics: dict[str, str | None]) -> tuple[str | None, str | None]:
    """(role, topic) of the sensor this run reads: the first declared scan role whose topic was found (else the
    first declared, with topic None); (None, None) for a backend that declares none."""
    declared = [r for r in SCAN_ROLES if r in spec.inputs]
    role = next((r for r in declared if topics.get(r) is not None), declared[0] if declared else None)
    return role, None if role is None else topics.get(role)

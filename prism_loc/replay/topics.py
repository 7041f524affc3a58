"""Which topic of a log plays which role in a replay (scan, odometry, TF, reference, ...), and where the
odometry comes from: the one place that decides it, for the session, `evaluate` and the app.

A role named by the user is checked (it must exist and have the role's type). Otherwise a role is found
by type, preferring its conventional ROS name (REP-105, nav2 defaults). Roles whose type does not tell
them apart (/tf and /tf_static share tf2_msgs/TFMessage; a reference can be any pose-carrying type) are
only taken by their conventional name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from prism_loc.errors import UserError
from prism_loc.evaluation.reference import REFERENCE_TYPES
from prism_loc.messages import Transform
from prism_loc.params import spec

TF_TYPE = "tf2_msgs/msg/TFMessage"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"

# role -> (accepted ROS types, conventional name, found by type when not at its conventional name)
ROLES: dict[str, tuple[tuple[str, ...], str, bool]] = {
    "scan": (("sensor_msgs/msg/LaserScan",), "/scan", True),
    "points": (("sensor_msgs/msg/PointCloud2",), "/points", True),
    "imu": (("sensor_msgs/msg/Imu",), "/imu", True),
    "gnss": (("sensor_msgs/msg/NavSatFix",), "/gnss", True),
    "odom": ((ODOMETRY_TYPE,), "/odom", True),
    "tf": ((TF_TYPE,), "/tf", False),
    "tf_static": ((TF_TYPE,), "/tf_static", False),
    "initialpose": (("geometry_msgs/msg/PoseWithCovarianceStamped",), "/initialpose", True),
    "map": (("nav_msgs/msg/OccupancyGrid",), "/map", True),
    "reference": (REFERENCE_TYPES, "/ground_truth", False),
}
# Resolved in this order, so that an Odometry-typed /ground_truth is the reference and never the odometry.
_ORDER = ("reference", "tf", "tf_static", "scan", "points", "imu", "gnss", "odom", "initialpose", "map")
ODOMETRY_PEEK_MESSAGES = 500  # /tf messages read at open time to find the odom -> base transform


# role -> the backend parameter that names its topic (nav2_amcl's scan_topic, map_topic).
TOPIC_PARAMS = {"scan": "scan_topic", "map": "map_topic"}


def topics_from_params(
    params: Any, index: Any, log: str, skip: set[str] | frozenset[str] = frozenset()
) -> dict[str, str]:
    """role -> topic for the topic parameters `params` sets away from their default (a nav2 file's
    `scan_topic: /front/scan`); a default ("scan") leaves the role to be found by type, and roles in `skip`
    (named by the user, or the map when a map file is given) are left alone. nav2 resolves a relative name in
    the node's namespace; a log has no namespace, so "front/scan" means /front/scan. A topic the log does not
    have is a UserError naming the parameter, since the user may not know that their nav2 file chose it."""
    fields = {info.name: info.default for info in spec(params)}
    named = {}
    for role, field in TOPIC_PARAMS.items():
        if role in skip or field not in fields or getattr(params, field) == fields[field]:
            continue
        value = getattr(params, field)
        topic = "/" + value.lstrip("/")
        if topic not in index.topics:
            have = ", ".join(sorted(index.topics)) or "none"
            raise UserError(
                f"{log}: parameter {field} is {value!r} but the log has no {topic} (topics: {have}); "
                f"set {field} to one of them, or name the topic (evaluate --topic {role}=TOPIC)"
            )
        named[role] = topic
    return named


def resolve_topics(index: Any, named: dict[str, str], log: str) -> dict[str, str | None]:
    """role -> topic (or None) for a `LogIndex`; `named` (role -> topic) comes from the user and is checked."""
    unknown = sorted(set(named) - set(ROLES))
    if unknown:
        raise UserError(f"topics: unknown role(s) {', '.join(unknown)}; expected some of {', '.join(ROLES)}")
    topics: dict[str, str | None] = {}
    taken: set[str] = set()
    for role in _ORDER:
        types, conventional, by_type = ROLES[role]
        name = named.get(role)
        if name is not None:
            info = index.topics.get(name)
            if info is None:
                have = ", ".join(sorted(index.topics)) or "none"
                raise UserError(f"{log}: no topic {name} for the {role} (topics: {have})")
            if info.ros_type not in types:
                raise UserError(f"{log}: topic {name} ({role}) is {info.ros_type}, expected {' or '.join(types)}")
            topics[role] = name
        elif conventional in index.topics and index.topics[conventional].ros_type in types:
            topics[role] = conventional
        elif by_type:
            candidates = [t for t, info in index.topics.items() if info.ros_type in types and t not in taken]
            topics[role] = candidates[0] if candidates else None
        else:
            topics[role] = None
        if topics[role] is not None:
            taken.add(topics[role])
    return topics


@dataclass(frozen=True)
class OdometrySource:
    """Where the session reads odometry for its own paths: an Odometry topic, or one odom -> base TF edge."""

    topic: str | None = None  # nav_msgs/Odometry topic
    parent: str | None = None  # the TF edge parent -> child when there is no Odometry topic
    child: str | None = None

    def matches(self, transform: Transform) -> bool:
        return self.topic is None and transform.frame_id == self.parent and transform.child_frame_id == self.child


def find_odometry(reader: Any, topics: dict[str, str | None], log: str, odom_frame: str = "odom") -> OdometrySource:
    """The odometry topic if there is one, else the first `odom_frame` -> child edge on /tf; a UserError if neither."""
    if topics["odom"] is not None:
        return OdometrySource(topic=topics["odom"])
    if topics["tf"] is not None:
        for count, message in enumerate(reader.messages([topics["tf"]])):
            for transform in message.msg.transforms:
                if transform.frame_id.lstrip("/") == odom_frame:
                    return OdometrySource(parent=transform.frame_id, child=transform.child_frame_id)
            if count + 1 >= ODOMETRY_PEEK_MESSAGES:
                break
    where = f"no {topics['tf']} {odom_frame} -> base transform in its first {ODOMETRY_PEEK_MESSAGES} messages"
    if topics["tf"] is None:
        where = "no /tf"
    raise UserError(f"{log}: no odometry: no {ODOMETRY_TYPE} topic and {where}")

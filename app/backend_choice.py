"""The backend for a map and a log (or a live robot's advertised topics) when the command line names none.

The map's kind decides the family: a `.pcd` is a point cloud, anything else (a Nav2 map.yaml, or no map: the log's
/map) an occupancy grid. Within the family the registry's declarations decide (`prism_loc.backends`: `map_kind`,
`inputs`, `needs_odometry`), never a list of names here, so a backend registered later takes part as it is:

- a backend fits the log when every input it declares has a topic and, if it needs odometry, the log has some
  (an Odometry topic or an odom -> base edge on /tf, as the session itself looks for it);
- of those that fit, the one that reads the most of the log wins: more inputs first (IMU + GNSS + points ->
  fusion3d), then one that uses the log's odometry over one that ignores it (points + odometry -> ndt3d), then
  the registry's order. A log with PointCloud2 alone fits a LiDAR-only backend (needs_odometry false) only.

A family with a single backend (the occupancy grid's laser2d) is chosen without reading the log: the session's
own checks then say what the log lacks, in its words.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from prism_loc.backends import BACKENDS, SENSOR_ROLES, BackendSpec, backend_spec
from prism_loc.errors import UserError
from prism_loc.io.log_reader import open_log
from prism_loc.replay.topics import ODOMETRY_TYPE, ROLES, find_odometry, resolve_topics

# --backend's help, the same for the studio, `evaluate` and `record`
BACKEND_HELP = (
    "estimator backend (default: laser2d on a Nav2 map or the log's /map; on a .pcd the point-cloud backend "
    "that fits the log's topics, printed with why)"
)
KIND_WORDS = {"occupancy_grid": "a 2D occupancy map", "point_cloud": "a point-cloud map (.pcd)"}


@dataclass(frozen=True)
class Choice:
    backend: str
    why: str  # one line for the user: "backend fusion3d: ... (--backend NAME to choose another)"
    read_log: bool  # false: the map's kind alone decided (one backend for it)


def backend_for(backend: str | None, map_path: str | None, log_path: str, topics: dict[str, str] | None = None) -> str:
    """`backend` as the user gave it, else the choice; the choice and why go to stderr when the log decided it
    (the map's kind alone is the documented default, and says nothing)."""
    if backend is not None:
        return backend
    choice = choose_backend(map_path, log_path, topics)
    if choice.read_log:
        print(f"prism-loc: {choice.why}", file=sys.stderr, flush=True)
    return choice.backend


def backend_for_live(url: str, map_path: str, topics: dict[str, str] | None = None) -> str:
    """`--connect` without `--backend`: the choice from what the robot's bridge advertises, printed with why. The
    odometry is an Odometry topic there (a /tf edge cannot be read before subscribing: name ndt3d for that)."""
    from prism_loc.live.session import advertised_index

    found = resolve_topics(advertised_index(url), dict(topics or {}), url)
    choice = choose_from_topics(map_kind_of(map_path), found, found.get("odom") is not None, url)
    print(f"prism-loc: {choice.why}", file=sys.stderr, flush=True)
    return choice.backend


def map_kind_of(map_path: str | None) -> str:
    """ "point_cloud" for a .pcd, else "occupancy_grid" (a Nav2 map.yaml, or no map: the log's /map)."""
    return "point_cloud" if map_path and Path(map_path).suffix.lower() == ".pcd" else "occupancy_grid"


def choose_backend(map_path: str | None, log_path: str, topics: dict[str, str] | None = None) -> Choice:
    """The backend for `map_path` and the log at `log_path` (`topics`: role -> topic the user named)."""
    kind = map_kind_of(map_path)
    family = [spec for spec in map(backend_spec, BACKENDS) if spec.map_kind == kind]  # in the registry's order
    if len(family) == 1:
        return Choice(family[0].name, f"backend {family[0].name}: the only one for {KIND_WORDS[kind]}", False)
    with open_log(log_path) as reader:
        found = resolve_topics(reader.index, dict(topics or {}), log_path)
        try:
            find_odometry(reader, found, log_path)
            odometry = True
        except UserError:
            odometry = False
    return choose_from_topics(kind, found, odometry, log_path)


def choose_from_topics(kind: str, found: dict[str, str | None], odometry: bool, log_path: str) -> Choice:
    """The rule above on topics already found by role (`found`) and whether there is odometry: a log's, or the
    topics a live robot's bridge advertises (`--connect`). `log_path` names the source in the error."""
    family = [spec for spec in map(backend_spec, BACKENDS) if spec.map_kind == kind]
    fitting = [spec for spec in family if not _missing(spec, found, odometry)]
    if not fitting:
        has = [topic for role, topic in found.items() if topic is not None and role in SENSOR_ROLES]
        lacks = "; ".join(f"{spec.name} needs {' and '.join(_missing(spec, found, odometry))}" for spec in family)
        raise UserError(
            f"{log_path}: no backend for {KIND_WORDS[kind]} fits this log (it has {' + '.join(has) or 'no sensor'}"
            f"{' + odometry' if odometry else ''}; {lacks}); name one with --backend "
            f"({', '.join(spec.name for spec in family)})"
        )
    best = max(fitting, key=lambda spec: (len(spec.inputs), spec.needs_odometry))  # max keeps the first of ties
    reads = [found[role] for role in best.inputs] + (["odometry"] if best.needs_odometry else [])
    return Choice(
        best.name,
        f"backend {best.name}: {KIND_WORDS[kind]} and a {'robot' if log_path.startswith(('ws://', 'wss://')) else 'log'}"
        f" with {' + '.join(reads)} "
        f"(--backend NAME to choose another)",
        True,
    )


def _missing(spec: BackendSpec, found: dict[str, str | None], odometry: bool) -> list[str]:
    """What `spec` needs that the log lacks, as the ROS types to record (empty: it fits)."""
    lacks = [ROLES[role][0][0] for role in spec.inputs if found.get(role) is None]
    if spec.needs_odometry and not odometry:
        lacks.append(f"odometry ({ODOMETRY_TYPE} or /tf odom -> base)")
    return lacks

"""The registry of estimator backends: a name on the command line or in a params file -> its class.

A new backend is a folder plus one line here. What the session, `evaluate` and the studio need to know
about it they read from `backend_spec(name)`, built from the class's own declarations:

- `map_kind`: "occupancy_grid" (a Nav2 map.yaml, or the log's /map) or "point_cloud" (a .pcd);
  `map_required` (default true): false for a backend that also runs without a map (fusion3d: IMU + GNSS);
- `inputs`: the topic roles it consumes (`prism_loc.replay.topics.ROLES`: "scan", "points", "imu",
  "gnss"); TF, odometry and initial poses reach every backend, a reference none;
- `capabilities`: "particles", "global_localization", "nav2_params" (reads nav2's `amcl:` files);
- `nav2_node`, `nav2_ignored_keys`: the node whose `ros__parameters` a nav2 file holds for it, and the ROS
  plumbing keys such files carry that are not parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

from prism_loc.errors import UserError
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.laser2d.localizer import Laser2dLocalizer
from prism_loc.lidar3d.localizer import Lidar3dLocalizer
from prism_loc.ndt3d.localizer import Ndt3dLocalizer

# Each class says which map it needs in `map_kind`: "occupancy_grid" (a Nav2 map.yaml) or "point_cloud" (a .pcd).
BACKENDS: dict[str, type] = {
    "laser2d": Laser2dLocalizer,
    "ndt3d": Ndt3dLocalizer,
    "fusion3d": Fusion3dLocalizer,
    "lidar3d": Lidar3dLocalizer,
}

MAP_KINDS = ("occupancy_grid", "point_cloud")
SENSOR_ROLES = ("scan", "points", "imu", "gnss")


@dataclass(frozen=True)
class BackendSpec:
    name: str
    cls: type
    map_kind: str
    inputs: tuple[str, ...]
    capabilities: frozenset[str]
    map_required: bool = True
    needs_odometry: bool = True  # false: runs without odom -> base_link (it then publishes map -> base_link)
    nav2_node: str | None = None
    nav2_ignored_keys: frozenset[str] = frozenset()

    @property
    def Params(self) -> type:  # noqa: N802 - the backend's own name for it
        return self.cls.Params

    @classmethod
    def of(cls, name: str, backend: type) -> BackendSpec:
        map_kind = getattr(backend, "map_kind", "occupancy_grid")
        inputs = tuple(getattr(backend, "inputs", ("scan", "points")))
        if map_kind not in MAP_KINDS:
            raise ValueError(f"backend {name}: map_kind {map_kind!r} is not one of {MAP_KINDS}")
        if not inputs or any(role not in SENSOR_ROLES for role in inputs):
            raise ValueError(f"backend {name}: inputs {inputs} must be among {SENSOR_ROLES}")
        return cls(
            name=name,
            cls=backend,
            map_kind=map_kind,
            inputs=inputs,
            capabilities=frozenset(getattr(backend, "capabilities", ())),
            map_required=bool(getattr(backend, "map_required", True)),
            needs_odometry=bool(getattr(backend, "needs_odometry", True)),
            nav2_node=getattr(backend, "nav2_node", None),
            nav2_ignored_keys=frozenset(getattr(backend, "nav2_ignored_keys", ())),
        )


def get_backend(name: str) -> type:
    """The Estimator class registered as `name`; a UserError lists the known ones."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise UserError(f"backend {name!r} is unknown; known backends: {', '.join(sorted(BACKENDS))}") from None


def backend_spec(name: str) -> BackendSpec:
    """What the session and the app need to know of backend `name` (see the module docstring)."""
    return BackendSpec.of(name, get_backend(name))

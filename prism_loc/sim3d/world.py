"""The 3D world: a ground with a ramp up to a raised yard, buildings, pillars and trees around a drive loop.

The map frame is ENU at the datum (x east, y north, z up, m). The ground is a function of x only: flat at
z = 0 west of the ramp, rising by `YARD_HEIGHT` over `RAMP_LENGTH` m with a quintic smoothstep (C2, so the
robot's vertical acceleration has no jumps), flat again on the yard. The drive loop (`path.py`) is a
rounded rectangle that climbs the ramp on its south side and comes down on its north side.

Objects are placed from the seed: one building per slot (a row south and north of the loop, one at each
end, two in the block inside the loop), each with a drawn size, offset and small yaw, then pillars and
trees by rejection sampling away from the loop and the buildings. Seen from the loop there are walls on
both sides and ahead at the ends, and pillars and trunks along the straights, so x, y and yaw are all
observable by a scan matcher.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # trimesh is imported where meshes are built: the simulator only, never on import
    import trimesh

EXTENT = ((-20.0, 20.0), (-16.0, 16.0))  # m, (x min, x max), (y min, y max)
RAMP_START = 0.0  # m, x where the ground starts to rise
RAMP_LENGTH = 8.0  # m
YARD_HEIGHT = 1.0  # m, the raised yard east of the ramp
GROUND_STEP = (0.25, 0.5)  # m, mesh grid in x, y: the mesh is within 1 mm of the analytic ground
CLEARANCE = 2.5  # m, no object closer than this to the loop's centre line
BASE_DEPTH = 1.0  # m, boxes and trunks reach this far below the ground so none floats above the ramp

# Building slots: (x range, y range) where a building's footprint centre may be, and the footprint
# (x size range, y size range) in m. The loop runs at y = +-7 between x = -13 and 13 (path.py).
BUILDING_SLOTS = (
    ((-15.0, -9.0), (-13.5, -12.0), (4.0, 7.0), (3.0, 5.0)),  # south row
    ((-5.0, 1.0), (-13.5, -12.0), (4.0, 7.0), (3.0, 5.0)),
    ((5.0, 11.0), (-13.5, -12.0), (4.0, 7.0), (3.0, 5.0)),
    ((-13.0, -7.0), (12.0, 13.5), (4.0, 7.0), (3.0, 5.0)),  # north row
    ((-3.0, 3.0), (12.0, 13.5), (4.0, 7.0), (3.0, 5.0)),
    ((7.0, 13.0), (12.0, 13.5), (4.0, 7.0), (3.0, 5.0)),
    ((-18.5, -17.5), (-3.0, 3.0), (2.5, 3.5), (5.0, 9.0)),  # west end
    ((17.5, 18.5), (-3.0, 3.0), (2.5, 3.5), (5.0, 9.0)),  # east end
    ((-7.0, -4.0), (-1.0, 1.0), (5.0, 7.0), (3.5, 5.0)),  # the block inside the loop
    ((3.0, 6.0), (-1.0, 1.0), (5.0, 7.0), (3.5, 5.0)),
)
BUILDING_HEIGHT = (3.0, 8.0)  # m above the ground at its centre
BUILDING_YAW_DEG = 8.0  # |deg|: not all walls parallel to the axes
PILLAR_COUNT, PILLAR_RADIUS, PILLAR_HEIGHT = 10, (0.15, 0.3), (2.5, 4.0)  # -, m, m
TREE_COUNT, TRUNK_RADIUS, TRUNK_HEIGHT, CROWN_RADIUS = 8, (0.12, 0.2), (1.8, 2.6), (0.9, 1.5)  # -, m, m, m


def smootherstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Perlin's quintic 6u^5 - 15u^4 + 10u^3 on [0, 1] (clamped), with its first and second derivative."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u**2 * (1.0 - u) ** 2, 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)


@dataclass(frozen=True)
class Ground:
    """The ground profile: flat, a ramp of `ramp_length` m from x = `ramp_start`, a yard `yard_height` m up."""

    ramp_start: float = RAMP_START  # m
    ramp_length: float = RAMP_LENGTH  # m
    yard_height: float = YARD_HEIGHT  # m

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(...) m, the ground under (x, y)."""
        h, _, _ = smootherstep((np.asarray(x, dtype=float) - self.ramp_start) / self.ramp_length)
        return self.yard_height * h + 0.0 * np.asarray(y, dtype=float)

    def gradient(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(..., 2) dz/dx, dz/dy of the ground."""
        _, dh, _ = smootherstep((np.asarray(x, dtype=float) - self.ramp_start) / self.ramp_length)
        dzdx = self.yard_height * dh / self.ramp_length
        return np.stack([dzdx, np.zeros_like(dzdx + np.asarray(y, dtype=float))], axis=-1)

    def describe(self) -> dict:
        return {
            "ramp_start_x_m": self.ramp_start,
            "ramp_length_m": self.ramp_length,
            "yard_height_m": self.yard_height,
            "profile": "z = yard_height * smootherstep((x - ramp_start_x) / ramp_length), flat in y",
        }


GROUND = Ground()  # the default world's (and the bundled sample's)


def ground_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(...) m, the default ground under (x, y)."""
    return GROUND.height(x, y)


def ground_gradient(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(..., 2) dz/dx, dz/dy of the default ground."""
    return GROUND.gradient(x, y)


@dataclass
class World:
    """The meshes, and what they are, for world.yaml."""

    mesh: trimesh.Trimesh  # everything, one mesh (the ground first)
    objects: list[dict] = field(default_factory=list)  # one dict per object: kind, centre, size ...
    ground: Ground = GROUND

    def describe(self) -> dict:
        return {
            "extent_m": {"x": list(EXTENT[0]), "y": list(EXTENT[1])},
            "ground": self.ground.describe(),
            "objects": self.objects,
            "triangles": int(len(self.mesh.faces)),
        }


def ground_mesh(ground: Ground = GROUND) -> trimesh.Trimesh:
    import trimesh

    (x0, x1), (y0, y1) = EXTENT
    xs = np.linspace(x0, x1, int(round((x1 - x0) / GROUND_STEP[0])) + 1)
    ys = np.linspace(y0, y1, int(round((y1 - y0) / GROUND_STEP[1])) + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.stack([gx, gy, ground.height(gx, gy)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(xs) - 1), np.arange(len(ys) - 1), indexing="ij")
    a = (i * len(ys) + j).reshape(-1)
    b, c, d = a + len(ys), a + len(ys) + 1, a + 1  # counter-clockwise seen from above: normals up
    faces = np.concatenate([np.stack([a, b, c], axis=-1), np.stack([a, c, d], axis=-1)])
    return trimesh.Trimesh(vertices, faces, process=False)


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    import trimesh

    m = trimesh.transformations.rotation_matrix(yaw, (0.0, 0.0, 1.0))
    m[:3, 3] = (x, y, z)
    return m


def _distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """(K,) m from each (K, 2) point to the nearest vertex of a densely sampled (P, 2) polyline."""
    return np.min(np.linalg.norm(points[:, None, :] - polyline[None, :, :], axis=-1), axis=1)


def build_world(
    rng: np.random.Generator, loop: np.ndarray, ground: Ground = GROUND, open_east_of: float | None = None
) -> World:
    """The world for one seed; `loop` (P, 2) is the drive's centre line sampled every ~0.1 m (kept clear).

    `open_east_of` (m): objects whose centre lies east of this x are left out (an open, sparse area). They are
    drawn all the same, so the objects kept are where they would be without it."""
    import trimesh

    def kept(x: float) -> bool:
        return open_east_of is None or x <= open_east_of

    meshes = [ground_mesh(ground)]
    objects: list[dict] = []
    slots = np.array(BUILDING_SLOTS)  # (S, 4, 2)
    u = rng.uniform(size=(len(slots), 5))
    low, span = slots[:, :, 0], slots[:, :, 1] - slots[:, :, 0]  # (S, 4): x, y, size x, size y
    cx, cy, size_x, size_y = (low + u[:, :4] * span).T
    height = BUILDING_HEIGHT[0] + u[:, 4] * (BUILDING_HEIGHT[1] - BUILDING_HEIGHT[0])
    yaw = np.deg2rad(rng.uniform(-BUILDING_YAW_DEG, BUILDING_YAW_DEG, size=len(slots)))
    centre = np.stack([cx, cy], axis=-1)
    for k in range(len(slots)):  # ten boxes: a loop over objects, not over rays or points
        if not kept(cx[k]):
            continue
        base = float(ground.height(cx[k], cy[k]))
        top = base + height[k]
        box = trimesh.creation.box(
            extents=(size_x[k], size_y[k], top + BASE_DEPTH),
            transform=_pose(cx[k], cy[k], (top - BASE_DEPTH) / 2.0, yaw[k]),
        )
        meshes.append(box)
        objects.append(
            {
                "kind": "building",
                "centre_m": [round(float(cx[k]), 3), round(float(cy[k]), 3)],
                "size_m": [round(float(size_x[k]), 3), round(float(size_y[k]), 3), round(float(height[k]), 3)],
                "yaw_deg": round(float(np.rad2deg(yaw[k])), 3),
            }
        )

    # Pillars and trees: candidates uniform over the extent, kept when clear of the loop and of every building
    # (its footprint's circumscribed circle plus 0.8 m), and of each other by 2 m; the first ones kept are used.
    (x0, x1), (y0, y1) = EXTENT
    candidates = np.stack([rng.uniform(x0 + 1, x1 - 1, 600), rng.uniform(y0 + 1, y1 - 1, 600)], axis=-1)
    kinds = np.where(rng.uniform(size=600) < PILLAR_COUNT / (PILLAR_COUNT + TREE_COUNT), "pillar", "tree")
    footprint = np.hypot(size_x, size_y) / 2.0 + 0.8
    clear = _distance_to_polyline(candidates, loop) > CLEARANCE
    clear &= np.all(np.linalg.norm(candidates[:, None] - centre[None], axis=-1) > footprint, axis=1)
    placed: list[np.ndarray] = []
    wanted = {"pillar": PILLAR_COUNT, "tree": TREE_COUNT}
    draws = rng.uniform(size=(600, 4))
    for i in np.flatnonzero(clear):  # a few hundred candidates at most, each checked against those placed
        if wanted[kinds[i]] == 0 or any(np.linalg.norm(candidates[i] - p) < 2.0 for p in placed):
            continue
        wanted[kinds[i]] -= 1
        placed.append(candidates[i])
        x, y = candidates[i]
        if not kept(x):
            continue
        base = float(ground.height(x, y))
        r = draws[i]
        if kinds[i] == "pillar":
            radius = PILLAR_RADIUS[0] + r[0] * np.ptp(PILLAR_RADIUS)
            tall = PILLAR_HEIGHT[0] + r[1] * np.ptp(PILLAR_HEIGHT)
            length = tall + BASE_DEPTH
            meshes.append(
                trimesh.creation.cylinder(radius, length, sections=24, transform=_pose(x, y, base + tall - length / 2))
            )
            objects.append(
                {
                    "kind": "pillar",
                    "centre_m": [round(float(x), 3), round(float(y), 3)],
                    "radius_m": round(float(radius), 3),
                    "height_m": round(float(tall), 3),
                }
            )
        else:
            radius = TRUNK_RADIUS[0] + r[0] * np.ptp(TRUNK_RADIUS)
            tall = TRUNK_HEIGHT[0] + r[1] * np.ptp(TRUNK_HEIGHT)
            crown = CROWN_RADIUS[0] + r[2] * np.ptp(CROWN_RADIUS)
            length = tall + BASE_DEPTH
            meshes.append(
                trimesh.creation.cylinder(radius, length, sections=16, transform=_pose(x, y, base + tall - length / 2))
            )
            cone = r[3] < 0.5  # a conifer: a cone crown; else a round crown
            if cone:
                crown_mesh = trimesh.creation.cone(crown, 2.5 * crown, sections=24, transform=_pose(x, y, base + tall))
            else:
                crown_mesh = trimesh.creation.icosphere(subdivisions=2, radius=crown)
                crown_mesh.apply_translation((x, y, base + tall + 0.8 * crown))
            meshes.append(crown_mesh)
            objects.append(
                {
                    "kind": "tree",
                    "centre_m": [round(float(x), 3), round(float(y), 3)],
                    "trunk_radius_m": round(float(radius), 3),
                    "trunk_height_m": round(float(tall), 3),
                    "crown": "cone" if cone else "sphere",
                    "crown_radius_m": round(float(crown), 3),
                }
            )
    mesh = trimesh.util.concatenate(meshes)
    return World(mesh=mesh, objects=objects, ground=ground)

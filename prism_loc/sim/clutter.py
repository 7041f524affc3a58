"""What a real building has that its map does not: unmapped boxes, walking people, and glass.

- Boxes (carts, crates, a parked robot) are added to the grid the lidar and the planner see, never to the
  saved map: the robot drives around them and its scans hit them, the estimator has no idea they exist. Half
  stand in the open parts of rooms, half against the corridor walls, none within 1 m of a door.
- People are 0.25 m discs walking back and forth along straight lines (the corridor's length, or across a
  room) at 0.6-1.2 m/s. They are ray cast analytically at each beam's own time; a beam starting inside a
  person (the robot walking "through" someone, since the planner does not know them) ignores that person.
- Glass: stretches of the corridor's walls are glass. They are in the map (mapping saw their frames), but
  a fraction `glass_miss` of the beams that reach a glass cell gets no echo from it: half of those pass
  through and return whatever is behind the glass, half are reflected away and return max range (+inf).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.sim.layout import WALL_CELLS, Box, Building
from prism_loc.sim.planner import clearance_map
from prism_loc.sim.raycast import cast_rays, surfaces_through_cell_centres

PERSON_RADIUS = 0.25  # m
PERSON_SPEED = (0.6, 1.2)  # m/s
BOX_SIZE_CELLS = (8, 24)  # 0.4 - 1.2 m sides
OPEN_BOX_CLEARANCE_M = 1.0  # m: a free-standing box leaves the robot (0.4 m clearance) a way round
DOOR_KEEP_OUT_CELLS = 20  # 1 m
GLASS_LENGTH_CELLS = (40, 80)  # 2 - 4 m glass stretches
GLASS_STRETCHES = 3


@dataclass(frozen=True)
class Clutter:
    """The unmapped parts of a world; all off by default."""

    boxes: int = 0  # unmapped static boxes asked for (one that finds no room in 50 tries is dropped)
    people: int = 0  # people walking
    glass_miss: float = 0.0  # fraction of beams reaching glass that get no echo from it

    @property
    def any(self) -> bool:
        return self.boxes > 0 or self.people > 0 or self.glass_miss > 0.0


@dataclass(frozen=True)
class Walker:
    start: np.ndarray  # (2,) m
    end: np.ndarray  # (2,) m
    speed: float  # m/s
    phase: float  # s into the walk at t = 0

    def at(self, t: np.ndarray) -> np.ndarray:
        """(..., 2) position at times `t` (s): a triangle wave from start to end and back."""
        length = float(np.hypot(*(self.end - self.start)))
        period = 2.0 * length / self.speed
        u = np.mod(np.asarray(t, float) + self.phase, period) / period  # 0..1 over a round trip
        f = 1.0 - np.abs(2.0 * u - 1.0)  # 0 -> 1 -> 0
        return self.start + f[..., None] * (self.end - self.start)


@dataclass
class Scene:
    """The world as the lidar sees it: the seen grid (map + boxes), glass cells, people."""

    grid: OccupancyGrid  # the map plus the unmapped boxes
    boxes: tuple[Box, ...]
    glass: np.ndarray  # (H, W) bool, glass cells (occupied in the map)
    walkers: tuple[Walker, ...]
    glass_miss: float


def _door_zones(building: Building) -> list[Box]:
    k = DOOR_KEEP_OUT_CELLS
    return [(r0 - k, c0 - k, r1 + k, c1 + k) for r0, c0, r1, c1 in (room.door for room in building.rooms)]


def _overlaps(a: Box, b: Box) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _place_boxes(building: Building, count: int, rng: np.random.Generator) -> tuple[Box, ...]:
    grid = building.grid
    clearance = clearance_map(grid)
    free = grid.data == 0
    doors = _door_zones(building)
    corridor = building.corridor
    boxes: list[Box] = []
    open_cells = np.argwhere(clearance >= OPEN_BOX_CLEARANCE_M + BOX_SIZE_CELLS[1] * grid.resolution)
    for i in range(count):
        for _attempt in range(50):
            h, w = (int(v) for v in rng.integers(BOX_SIZE_CELLS[0], BOX_SIZE_CELLS[1] + 1, 2))
            if i % 2 == 0 and len(open_cells):  # free-standing, in the open
                r, c = open_cells[int(rng.integers(len(open_cells)))]
                box = (int(r) - h // 2, int(c) - w // 2, int(r) - h // 2 + h, int(c) - w // 2 + w)
            else:  # against a corridor wall, at most 0.6 m deep so the corridor stays passable
                h = min(h, 12)
                c = int(rng.integers(corridor[1], corridor[3] - w))
                r = corridor[0] if rng.random() < 0.5 else corridor[2] - h
                box = (r, c, r + h, c + w)
            if not free[box[0] : box[2], box[1] : box[3]].all():
                continue
            if any(_overlaps(box, d) for d in doors):
                continue
            margin = 20  # 1 m between boxes
            if any(_overlaps(box, (b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin)) for b in boxes):
                continue
            boxes.append(box)
            break
    return tuple(boxes)


def _glass(building: Building, rng: np.random.Generator) -> np.ndarray:
    """Stretches of the corridor's two walls (the wall cells just outside it), away from doors."""
    grid = building.grid
    mask = np.zeros(grid.data.shape, dtype=bool)
    corridor = building.corridor
    doors = _door_zones(building)
    placed = 0
    for _attempt in range(50 * GLASS_STRETCHES):
        if placed == GLASS_STRETCHES:
            break
        length = int(rng.integers(GLASS_LENGTH_CELLS[0], GLASS_LENGTH_CELLS[1] + 1))
        c = int(rng.integers(corridor[1], max(corridor[1] + 1, corridor[3] - length)))
        rows = (
            (corridor[0] - WALL_CELLS, corridor[0]) if rng.random() < 0.5 else (corridor[2], corridor[2] + WALL_CELLS)
        )
        stretch = (rows[0], c, rows[1], c + length)
        if any(_overlaps(stretch, d) for d in doors) or mask[stretch[0] : stretch[2], stretch[1] : stretch[3]].any():
            continue
        mask[stretch[0] : stretch[2], stretch[1] : stretch[3]] = True
        placed += 1
    return mask & grid.occupied


def _walkers(building: Building, count: int, rng: np.random.Generator) -> tuple[Walker, ...]:
    """Half along the corridor, half across rooms (between two points 0.5 m from the room's walls)."""
    grid = building.grid
    res = grid.resolution
    walkers = []
    for i in range(count):
        if i % 2 == 0:
            r0, c0, r1, c1 = building.corridor
            row = float(rng.uniform(r0 + 0.3 * (r1 - r0), r1 - 0.3 * (r1 - r0)))
            ends = np.array([[row, c0 + 10.0], [row, c1 - 10.0]])
        else:
            room = building.rooms[int(rng.integers(len(building.rooms)))]
            r0, c0, r1, c1 = room.box
            k = 10  # 0.5 m
            ends = np.stack([rng.uniform(r0 + k, r1 - k, 2), rng.uniform(c0 + k, c1 - k, 2)], axis=-1)
        start, end = grid.cell_to_world(ends)
        if np.hypot(*(end - start)) < 1.0:
            end = start + np.array([1.0, 0.0]) * res * 20
        speed = float(rng.uniform(*PERSON_SPEED))
        walkers.append(Walker(start, end, speed, float(rng.uniform(0.0, 100.0))))
    return tuple(walkers)


def build_scene(building: Building, clutter: Clutter, rng: np.random.Generator) -> Scene:
    boxes = _place_boxes(building, clutter.boxes, rng) if clutter.boxes else ()
    data = building.grid.data.copy()
    for r0, c0, r1, c1 in boxes:
        data[r0:r1, c0:c1] = 100
    grid = OccupancyGrid(data=data, resolution=building.grid.resolution, origin=building.grid.origin.copy())
    glass = _glass(building, rng) if clutter.glass_miss > 0.0 else np.zeros(data.shape, dtype=bool)
    walkers = _walkers(building, clutter.people, rng) if clutter.people else ()
    return Scene(grid, boxes, glass, walkers, clutter.glass_miss)


def _ray_disc(origins: np.ndarray, angles: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """(R,) distance along each ray to a disc (inf when missed, or when the ray starts inside it)."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    m = origins - centres
    b = np.sum(m * d, axis=-1)
    c = np.sum(m * m, axis=-1) - radius**2
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0.0) & (c > 0.0) & (t > 0.0), t, np.inf)


def scene_ranges(
    scene: Scene, origins: np.ndarray, angles: np.ndarray, times: np.ndarray, max_range: float, rng: np.random.Generator
) -> np.ndarray:
    """(R,) exact ranges (m, inf for none) of rays (origins (R, 2), world angles (R,), times (R,) s), to surfaces
    through the middle of the occupied cells as `lidar.true_ranges` casts them."""
    ranges = cast_rays(surfaces_through_cell_centres(scene.grid), origins, angles, max_range)
    if scene.glass.any():
        hit = np.isfinite(ranges)
        ahead = origins + (ranges + 0.25 * scene.grid.resolution)[:, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=-1
        )
        cells = scene.grid.world_to_cell(np.where(hit[:, None], ahead, origins))
        inside = scene.grid.contains(cells)
        on_glass = np.zeros(len(ranges), dtype=bool)
        on_glass[inside] = scene.glass[cells[inside, 0], cells[inside, 1]]
        on_glass &= hit
        miss = on_glass & (rng.random(len(ranges)) < scene.glass_miss)
        through = miss & (rng.random(len(ranges)) < 0.5)
        ranges[miss & ~through] = np.inf  # reflected away: no echo
        if through.any():
            clear = scene.grid.data.copy()
            clear[scene.glass] = 0
            clear_grid = OccupancyGrid(data=clear, resolution=scene.grid.resolution, origin=scene.grid.origin)
            ranges[through] = cast_rays(
                surfaces_through_cell_centres(clear_grid), origins[through], angles[through], max_range
            )
    for walker in scene.walkers:
        ranges = np.minimum(ranges, _ray_disc(origins, angles, walker.at(times), PERSON_RADIUS))
    return np.where(ranges <= max_range, ranges, np.inf)

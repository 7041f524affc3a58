"""Generated buildings for the simulator: rooms, doors, a corridor and furniture on a 0.05 m grid.

A building is described as boxes of whole cells: free space (rooms, the corridor, door openings) and
furniture. Walls are the cells within `WALL_CELLS` of free space that are not free themselves and
everything further out is unknown, which is how a map_saver map of a real building looks. Working in
whole cells makes two rooms built from the same description identical cell for cell, which the
"twin_rooms" and "office4" layouts need (a scan from inside one twin must fit the other just as well).

Rooms sit in two rows on either side of a horizontal corridor; each has one door onto it. "corridor" is the
exception: a 36 m corridor with four small offices spread along it and plain walls between their doors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from prism_loc.errors import UserError
from prism_loc.maps.occupancy import OccupancyGrid

RESOLUTION = 0.05  # m / cell, the usual Nav2 map resolution
WALL_CELLS = 3  # 0.15 m walls
MARGIN_CELLS = 20  # 1 m of unknown around the building
DOOR_CELLS = 22  # 1.1 m doors: a 0.55 m clearance at the centre of the opening
CORRIDOR_CELLS = 40  # 2 m corridor
LENGTH_CELLS = 480  # 24 m building length along the corridor
CORRIDOR_LAYOUT_CELLS = 720  # 36 m: the "corridor" layout's length
LAYOUTS = ("rooms", "twin_rooms", "office4", "corridor")

Box = tuple[int, int, int, int]  # (row0, col0, row1, col1), half-open, in cells


@dataclass(frozen=True)
class Room:
    name: str
    box: Box  # the room's bounding rectangle of free space
    door: Box  # the opening through the wall onto the corridor
    notch: Box | None = None  # a corner cut away from the rectangle (an irregular room)
    furniture: tuple[Box, ...] = ()  # occupied boxes inside the room


@dataclass
class Building:
    grid: OccupancyGrid
    layout: str
    rooms: tuple[Room, ...]
    corridor: Box
    pillars: tuple[Box, ...]  # occupied boxes in the corridor
    start_room: str
    route: tuple[str, ...]  # rooms visited first, in order; afterwards the drive picks rooms at random
    twins: tuple[str, ...] = field(default=())  # names of identical rooms ("twin_rooms")

    def room(self, name: str) -> Room:
        return next(r for r in self.rooms if r.name == name)

    def patch(self, name: str) -> np.ndarray:
        """The grid cells of a room including its walls (for comparing twins)."""
        r0, c0, r1, c1 = self.room(name).box
        return self.grid.data[r0 - WALL_CELLS : r1 + WALL_CELLS, c0 - WALL_CELLS : c1 + WALL_CELLS]


def _fill(mask: np.ndarray, box: Box, value: bool | int = True) -> None:
    r0, c0, r1, c1 = box
    mask[r0:r1, c0:c1] = value


def _overlaps(a: Box, b: Box, gap: int = 0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _rasterise(height: int, width: int, rooms: list[Room], corridor: Box, pillars: list[Box]) -> np.ndarray:
    free = np.zeros((height, width), dtype=bool)
    _fill(free, corridor)
    for room in rooms:
        _fill(free, room.box)
        if room.notch is not None:
            _fill(free, room.notch, False)
        _fill(free, room.door)
    walls = ndimage.binary_dilation(free, structure=np.ones((3, 3), bool), iterations=WALL_CELLS) & ~free
    data = np.full((height, width), -1, dtype=np.int8)
    data[free] = 0
    data[walls] = 100
    for box in [b for room in rooms for b in room.furniture] + pillars:
        _fill(data, box, 100)
    return data


def _furnish(rng: np.random.Generator, box: Box, far_rows: tuple[int, int], notch: Box | None) -> tuple[Box, ...]:
    """1-3 pieces (table, shelf against the far wall, pillar) in the half of the room away from the door.

    Keeping the door half empty keeps the room reachable from its door, whatever is drawn.
    """
    r0, c0, r1, c1 = box
    lo, hi = far_rows
    pieces: list[Box] = []
    blocked = [notch] if notch is not None else []
    for _ in range(int(rng.integers(1, 4))):
        for _attempt in range(20):
            kind = rng.choice(["table", "shelf", "pillar"])
            if kind == "table":  # 0.8 x 1.4 m, either way round
                h, w = (16, 28) if rng.random() < 0.5 else (28, 16)
                top = int(rng.integers(lo, max(lo + 1, hi - h)))
            elif kind == "shelf":  # 0.4 m deep, 1.5-2.5 m long, against the far wall
                h, w = 8, int(rng.integers(30, 51))
                top = r0 if lo == r0 else r1 - h
            else:  # a 0.3 m square pillar
                h, w = 6, 6
                top = int(rng.integers(lo, max(lo + 1, hi - h)))
            left = int(rng.integers(c0, max(c0 + 1, c1 - w)))
            piece = (top, left, top + h, left + w)
            if piece[0] < lo or piece[2] > hi or piece[3] > c1:
                continue
            # 0.6 m between pieces and around the notch, so no narrow gaps look like passages
            if any(_overlaps(piece, other, gap=12) for other in pieces + blocked):
                continue
            pieces.append(piece)
            break
    return tuple(pieces)


def _partition(rng: np.random.Generator, count: int, minimum: int) -> list[int]:
    """`count` room widths (cells) that fill the building length with walls between them."""
    total = LENGTH_CELLS - (count - 1) * WALL_CELLS
    extra = total - count * minimum
    widths = [minimum + int(f * extra) for f in rng.dirichlet(np.ones(count))]
    widths[-1] += total - sum(widths)
    return widths


def _row_of_rooms(
    rng: np.random.Generator, prefix: str, widths: list[int], depths: list[int], corridor: Box, above: bool
) -> list[Room]:
    rooms = []
    col = corridor[1]
    for i, (width, depth) in enumerate(zip(widths, depths, strict=True)):
        if above:
            box = (corridor[2] + WALL_CELLS, col, corridor[2] + WALL_CELLS + depth, col + width)
            door_rows = (corridor[2], corridor[2] + WALL_CELLS)
            far_rows = (box[0] + depth // 2, box[2])
        else:
            box = (corridor[0] - WALL_CELLS - depth, col, corridor[0] - WALL_CELLS, col + width)
            door_rows = (corridor[0] - WALL_CELLS, corridor[0])
            far_rows = (box[0], box[0] + depth // 2)
        door_col = int(rng.integers(col + 8, col + width - 8 - DOOR_CELLS))
        door = (door_rows[0], door_col, door_rows[1], door_col + DOOR_CELLS)
        notch = None
        if rng.random() < 0.5:  # cut a far corner: an L-shaped room
            nh, nw = int(depth * rng.uniform(0.3, 0.45)), int(width * rng.uniform(0.3, 0.45))
            nr = box[2] - nh if above else box[0]
            nc = box[1] if rng.random() < 0.5 else box[3] - nw
            notch = (nr, nc, nr + nh, nc + nw)
        rooms.append(Room(f"{prefix}{i}", box, door, notch, _furnish(rng, box, far_rows, notch)))
        col += width + WALL_CELLS
    return rooms


def _corridor_pillars(
    rng: np.random.Generator, corridor: Box, doors: list[Box], count: int, start_col: int
) -> list[Box]:
    """0.3 m pillars against the corridor walls, at least 1.5 m from any door opening."""
    pillars: list[Box] = []
    for _attempt in range(50 * count):
        if len(pillars) == count:
            break
        col = int(rng.integers(max(start_col, corridor[1] + 10), corridor[3] - 16))
        row = corridor[0] if rng.random() < 0.5 else corridor[2] - 6
        pillar = (row, col, row + 6, col + 6)
        if any(_overlaps(pillar, (corridor[0], d[1], corridor[2], d[3]), gap=30) for d in doors):
            continue
        if any(_overlaps(pillar, other, gap=40) for other in pillars):
            continue
        pillars.append(pillar)
    return pillars


def _frame(rows_below: int, rows_above: int, length: int = LENGTH_CELLS) -> tuple[int, int, Box]:
    """Grid height, width and the corridor box for rooms up to `rows_below` / `rows_above` cells deep."""
    height = 2 * MARGIN_CELLS + 4 * WALL_CELLS + rows_below + CORRIDOR_CELLS + rows_above
    width = 2 * MARGIN_CELLS + 2 * WALL_CELLS + length
    row0 = MARGIN_CELLS + 2 * WALL_CELLS + rows_below
    col0 = MARGIN_CELLS + WALL_CELLS
    return height, width, (row0, col0, row0 + CORRIDOR_CELLS, col0 + length)


def _side_room(
    rng: np.random.Generator,
    name: str,
    corridor: Box,
    col: int,
    width: int,
    depth: int,
    north: bool,
    door_offset: int,
    furniture: tuple[Box, ...] | None = None,
) -> Room:
    """A room of `width` x `depth` cells on one side of the corridor from column `col`, its door `door_offset`
    cells from its left edge; furnished at random unless `furniture` (absolute boxes) is given."""
    if north:
        box = (corridor[2] + WALL_CELLS, col, corridor[2] + WALL_CELLS + depth, col + width)
        door = (corridor[2], col + door_offset, corridor[2] + WALL_CELLS, col + door_offset + DOOR_CELLS)
        far_rows = (box[0] + depth // 2, box[2])
    else:
        box = (corridor[0] - WALL_CELLS - depth, col, corridor[0] - WALL_CELLS, col + width)
        door = (corridor[0] - WALL_CELLS, col + door_offset, corridor[0], col + door_offset + DOOR_CELLS)
        far_rows = (box[0], box[0] + depth // 2)
    if furniture is None:
        furniture = _furnish(rng, box, far_rows, None)
    return Room(name, box, door, None, furniture)


def _grid(data: np.ndarray) -> OccupancyGrid:
    # Put the map frame's origin near the middle of the building, as a SLAM run started there would.
    height, width = data.shape
    origin = (-round(width / 2) * RESOLUTION, -round(height / 2) * RESOLUTION, 0.0)
    return OccupancyGrid(data=data, resolution=RESOLUTION, origin=np.array(origin))


def rooms_layout(rng: np.random.Generator) -> Building:
    """Irregular rooms of 5-7 m with furniture on both sides of a corridor with pillars, about 26 x 18 m."""
    height, width, corridor = _frame(rows_below=130, rows_above=140)
    bottom_count, top_count = int(rng.integers(3, 5)), int(rng.integers(3, 5))
    bottom = _row_of_rooms(
        rng, "south", _partition(rng, bottom_count, 100), list(rng.integers(90, 131, bottom_count)), corridor, False
    )
    top = _row_of_rooms(
        rng, "north", _partition(rng, top_count, 100), list(rng.integers(100, 141, top_count)), corridor, True
    )
    rooms = bottom + top
    pillars = _corridor_pillars(rng, corridor, [r.door for r in rooms], count=3, start_col=corridor[1])
    data = _rasterise(height, width, rooms, corridor, pillars)
    names = [r.name for r in rooms]
    start = names[int(rng.integers(len(names)))]
    return Building(_grid(data), "rooms", tuple(rooms), corridor, tuple(pillars), start, route=())


def twin_rooms_layout(rng: np.random.Generator) -> Building:
    """Two identical 6 x 6 m rooms side by side (same furniture, same door offset); the rest differs.

    The robot starts in `twin_a`; the route leads out through its door along the corridor (whose closed
    end is 2 m from twin_a's door but 8 m from twin_b's) into `south0` across the corridor, then to the
    large room `hall` (pillars, a notch) and `south1`, none of which resembles the twins.
    """
    height, width, corridor = _frame(rows_below=130, rows_above=140)
    c0 = corridor[1]
    twin_w, twin_d = 120, 120
    twin_box_a = (corridor[2] + WALL_CELLS, c0, corridor[2] + WALL_CELLS + twin_d, c0 + twin_w)
    furniture = _furnish(rng, twin_box_a, (twin_box_a[0] + twin_d // 2, twin_box_a[2]), None)
    door_offset = 40  # cells from the room's left edge, the same for both twins

    def twin(name: str, col: int) -> Room:
        shift = col - c0
        box = (twin_box_a[0], col, twin_box_a[2], col + twin_w)
        door = (corridor[2], col + door_offset, corridor[2] + WALL_CELLS, col + door_offset + DOOR_CELLS)
        moved = tuple((r0, a + shift, r1, b + shift) for r0, a, r1, b in furniture)
        return Room(name, box, door, None, moved)

    hall_c0 = c0 + 2 * (twin_w + WALL_CELLS)
    hall_box = (corridor[2] + WALL_CELLS, hall_c0, corridor[2] + WALL_CELLS + 140, c0 + LENGTH_CELLS)
    hall_pillars = tuple(
        (hall_box[0] + r, hall_c0 + c, hall_box[0] + r + 8, hall_c0 + c + 8) for r, c in [(40, 50), (40, 130), (95, 90)]
    )
    hall = Room(
        "hall",
        hall_box,
        (corridor[2], hall_c0 + 150, corridor[2] + WALL_CELLS, hall_c0 + 150 + DOOR_CELLS),
        (hall_box[2] - 50, hall_box[3] - 70, hall_box[2], hall_box[3]),
        hall_pillars,
    )
    south_w = [200, LENGTH_CELLS - 200 - WALL_CELLS]
    south_d = [110, 130]
    # South doors sit away from the twins' doors (cols 40-62 and 163-185 of the building) so the view
    # through either twin's door shows the same plain corridor wall.
    south_door_cols = [c0 + 110, c0 + 203 + 150]
    south = []
    col = c0
    for i, (w, d) in enumerate(zip(south_w, south_d, strict=True)):
        box = (corridor[0] - WALL_CELLS - d, col, corridor[0] - WALL_CELLS, col + w)
        door = (corridor[0] - WALL_CELLS, south_door_cols[i], corridor[0], south_door_cols[i] + DOOR_CELLS)
        south.append(Room(f"south{i}", box, door, None, _furnish(rng, box, (box[0], box[0] + d // 2), None)))
        col += w + WALL_CELLS
    rooms = [twin("twin_a", c0), twin("twin_b", c0 + twin_w + WALL_CELLS), hall, *south]
    # Corridor pillars only beyond the twins, so the corridor in front of both doors looks the same.
    pillars = _corridor_pillars(rng, corridor, [r.door for r in rooms], count=3, start_col=hall_c0 + 20)
    data = _rasterise(height, width, rooms, corridor, pillars)
    return Building(
        _grid(data),
        "twin_rooms",
        tuple(rooms),
        corridor,
        tuple(pillars),
        "twin_a",
        ("south0", "hall", "south1"),
        ("twin_a", "twin_b"),
    )


def office4_layout(rng: np.random.Generator) -> Building:
    """Four identical 5 x 6 m offices in a row north of the corridor (same furniture, same door offset), a
    narrow kitchen after them, and differently furnished rooms south of the corridor.

    The robot starts in `office1` and visits the other three offices before the south rooms: a scan from
    any office fits all four, only the corridor's ends and the south doors tell them apart.
    """
    height, width, corridor = _frame(rows_below=120, rows_above=120)
    c0 = corridor[1]
    office_w, office_d, door_offset = 100, 120, 30
    first = _side_room(rng, "office0", corridor, c0, office_w, office_d, True, door_offset)
    rooms = [first]
    for i in range(1, 4):
        shift = i * (office_w + WALL_CELLS)
        moved = tuple((r0, a + shift, r1, b + shift) for r0, a, r1, b in first.furniture)
        rooms.append(_side_room(rng, f"office{i}", corridor, c0 + shift, office_w, office_d, True, door_offset, moved))
    kitchen_c0 = c0 + 4 * (office_w + WALL_CELLS)
    kitchen_w = LENGTH_CELLS - 4 * (office_w + WALL_CELLS)
    rooms.append(_side_room(rng, "kitchen", corridor, kitchen_c0, kitchen_w, 90, True, (kitchen_w - DOOR_CELLS) // 2))
    south_count = 3
    widths = _partition(rng, south_count, 120)
    col = c0
    for i, w in enumerate(widths):
        depth = int(rng.integers(90, 121))
        offset = int(rng.integers(8, w - 8 - DOOR_CELLS))
        rooms.append(_side_room(rng, f"south{i}", corridor, col, w, depth, False, offset))
        col += w + WALL_CELLS
    data = _rasterise(height, width, rooms, corridor, [])
    offices = ("office0", "office1", "office2", "office3")
    return Building(
        _grid(data), "office4", tuple(rooms), corridor, (), "office1", ("office0", "office2", "office3"), offices
    )


def corridor_layout(rng: np.random.Generator) -> Building:
    """A 36 m x 2 m corridor with few features: four 4 x 4 m offices, two at its ends and two spread along it
    on alternating sides, and nothing but plain wall between their doors (8-12 m stretches)."""
    depth = 80
    height, width, corridor = _frame(rows_below=depth, rows_above=depth, length=CORRIDOR_LAYOUT_CELLS)
    c0 = corridor[1]
    room_w = 80
    # Columns of the four rooms: the ends, and two drawn in the middle thirds so each world differs.
    cols = [
        c0,
        c0 + int(rng.integers(200, 260)),
        c0 + int(rng.integers(420, 480)),
        c0 + CORRIDOR_LAYOUT_CELLS - room_w,
    ]
    rooms = [
        _side_room(
            rng, f"office{i}", corridor, col, room_w, depth, i % 2 == 0, int(rng.integers(8, room_w - 8 - DOOR_CELLS))
        )
        for i, col in enumerate(cols)
    ]
    data = _rasterise(height, width, rooms, corridor, [])
    return Building(_grid(data), "corridor", tuple(rooms), corridor, (), "office0", ("office2", "office3", "office1"))


def build_layout(layout: str, rng: np.random.Generator) -> Building:
    if layout == "rooms":
        return rooms_layout(rng)
    if layout == "twin_rooms":
        return twin_rooms_layout(rng)
    if layout == "office4":
        return office4_layout(rng)
    if layout == "corridor":
        return corridor_layout(rng)
    raise UserError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")

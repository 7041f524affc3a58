"""Pure-numpy geometry for the scene: arrow meshes, weight colours, ellipses, polylines, the map texture.

Nothing here touches viser, so every shape the layers send can be checked in unit tests with numbers.
Conventions: planar poses (x, y, yaw) in m, m, rad; viser quaternions are (w, x, y, z).
"""

from __future__ import annotations

import numpy as np

from prism_loc.maps.occupancy import OccupancyGrid

# Largest texture edge we send (px). WebGL guarantees 4096 but swiftshader and phones struggle above 2048,
# and a 2000 x 2000 PNG already costs ~60 ms to encode.
MAX_TEXTURE_PX = 2048

# Map colours (RGB). Unknown is a blue-grey, not RViz's grey, so that it cannot be mistaken for
# "50 % occupied" on the grey ramp between free and occupied.
UNKNOWN_RGB = np.array([176, 186, 204], dtype=np.uint8)
FREE_RGB = np.array([236, 240, 246], dtype=np.float32)  # a blue-white: free space must not vanish into the white page
OCCUPIED_RGB = np.array([20, 20, 28], dtype=np.float32)


def wxyz_from_yaw(yaw: np.ndarray | float) -> np.ndarray:
    """(..., 4) viser quaternions (w, x, y, z) of rotations by `yaw` about +z."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def arrow_mesh(length: float = 1.0, width: float = 0.55) -> tuple[np.ndarray, np.ndarray]:
    """A flat arrow head in the xy plane pointing along +x, centred on the origin: (V, 3) vertices, (F, 3) faces.

    A notched triangle (4 vertices, 2 faces) reads as a direction even when thousands overlap.
    """
    half = 0.5 * length
    vertices = np.array(
        [[half, 0.0, 0.0], [-half, 0.5 * width, 0.0], [-0.25 * half, 0.0, 0.0], [-half, -0.5 * width, 0.0]],
        dtype=np.float32,
    )
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    return vertices, faces


# Particle weight, lightest -> heaviest. Darker than they look: the scene's lighting brightens instance colours a lot
# (seen in the browser).
WEIGHT_STOPS = np.array([[30, 60, 200], [235, 130, 0], [190, 0, 0]], dtype=np.float64)


def weight_colors(weights: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours from particle weights: blue (lightest) -> orange -> red (heaviest).

    Weights are scaled by their maximum, so the colour shows relative support even right after a resample
    (all equal: all the heaviest colour, which is what a uniform set means).
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    top = w.max()
    t = w / top if top > 0 else np.ones_like(w)
    stops = WEIGHT_STOPS
    pos = np.clip(t, 0.0, 1.0) * (len(stops) - 1)
    lower = np.minimum(pos.astype(np.int64), len(stops) - 2)
    frac = (pos - lower)[:, None]
    return np.round(stops[lower] * (1 - frac) + stops[lower + 1] * frac).astype(np.uint8)


def covariance_ellipse(mean_xy: np.ndarray, cov_xy: np.ndarray, n_sigma: float = 2.0, n_points: int = 64) -> np.ndarray:
    """(n_points, 2) closed outline of the n-sigma ellipse of a 2x2 covariance (eigen-decomposition)."""
    values, vectors = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    radii = n_sigma * np.sqrt(np.clip(values, 0.0, None))
    t = np.linspace(0.0, 2.0 * np.pi, n_points, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t)], axis=-1)
    return np.asarray(mean_xy)[:2] + (circle * radii) @ vectors.T


def closed_segments(points: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(K, 2, 3) segments joining consecutive points of a closed outline (K, 2)."""
    return polyline_segments(np.vstack([points, points[:1]]), z)


def polyline_segments(points: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(K-1, 2, 3) float32 segments joining consecutive points (K, 2+) at height z."""
    points = np.asarray(points, dtype=np.float64)[:, :2]
    xyz = np.concatenate([points, np.full((len(points), 1), z)], axis=1).astype(np.float32)
    if len(xyz) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    return np.stack([xyz[:-1], xyz[1:]], axis=1)


def heading_wedge(pose: np.ndarray, yaw_std: float, length: float = 1.0, n_sigma: float = 2.0) -> np.ndarray:
    """(2 + 16, 2) points of the heading spread: rays at yaw -/+ n_sigma * std and the arc between them."""
    x, y, yaw = (float(v) for v in pose[:3])
    spread = min(n_sigma * max(yaw_std, 0.0), np.pi)
    angles = yaw + np.linspace(-spread, spread, 16)
    arc = np.stack([x + length * np.cos(angles), y + length * np.sin(angles)], axis=-1)
    return np.vstack([[x, y], arc, [x, y]])


def downsample_occupancy(data: np.ndarray, max_px: int = MAX_TEXTURE_PX) -> tuple[np.ndarray, int]:
    """Reduce an (H, W) int8 occupancy grid by an integer factor so no edge exceeds `max_px`.

    Each output cell takes the maximum of its block: occupied (>= 65) beats free (0..64) beats unknown (-1),
    so one-cell walls survive a 4000 x 4000 map shrunk to 2000 x 2000. Returns (reduced, factor).
    """
    h, w = data.shape
    factor = max(1, int(np.ceil(max(h, w) / max_px)))
    if factor == 1:
        return data, 1
    hp, wp = -(-h // factor) * factor, -(-w // factor) * factor
    padded = np.full((hp, wp), -1, dtype=np.int8)
    padded[:h, :w] = data
    return padded.reshape(hp // factor, factor, wp // factor, factor).max(axis=(1, 3)), factor


def occupancy_texture(grid: OccupancyGrid, max_px: int = MAX_TEXTURE_PX) -> tuple[np.ndarray, float, float]:
    """RGB image of the grid for `scene.add_image`, and its size in metres (width, height).

    Free cells are near-white, occupied near-black with the occupancy probability as a grey ramp between,
    unknown blue-grey. viser lays an image's row 0 along its -y edge, and the grid's row 0 is at its origin
    (the -y edge: `OccupancyGrid` already undid the map.yaml image's top-down rows), so no flip here; checked
    in the browser against a marker drawn at a known cell.
    """
    data, factor = downsample_occupancy(grid.data, max_px)
    p = np.clip(data.astype(np.float32), 0.0, 100.0)[..., None] / 100.0
    rgb = np.round(FREE_RGB * (1.0 - p) + OCCUPIED_RGB * p).astype(np.uint8)
    rgb[data < 0] = UNKNOWN_RGB
    return (
        np.ascontiguousarray(rgb),
        data.shape[1] * factor * grid.resolution,
        data.shape[0] * factor * grid.resolution,
    )


def grid_center_pose(grid: OccupancyGrid, width_m: float, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), wxyz (4,)) placing a width_m x height_m image, centred, over the grid (origin yaw honoured)."""
    x0, y0, yaw = grid.origin
    c, s = np.cos(yaw), np.sin(yaw)
    cx = x0 + c * 0.5 * width_m - s * 0.5 * height_m
    cy = y0 + s * 0.5 * width_m + c * 0.5 * height_m
    return np.array([cx, cy, 0.0]), wxyz_from_yaw(yaw)


def likelihood_image(
    field: np.ndarray, resolution: float, max_px: int = MAX_TEXTURE_PX
) -> tuple[np.ndarray, float, float]:
    """RGBA image of an estimator's (H, W) measurement field in [0, 1] (row 0 at the origin, like the grid).

    The estimator computes the field; this only colours it: red, opaque where the field is 1, transparent
    where it is 0 so the map shows through. Blocks keep their maximum, so thin walls survive the downsampling.
    Returns the image and its size in metres, like `occupancy_texture`.
    """
    h, w = field.shape
    factor = max(1, int(np.ceil(max(h, w) / max_px)))
    hp, wp = -(-h // factor) * factor, -(-w // factor) * factor
    padded = np.zeros((hp, wp), dtype=np.float32)
    padded[:h, :w] = field
    reduced = padded.reshape(hp // factor, factor, wp // factor, factor).max(axis=(1, 3))
    size_m = (reduced.shape[1] * factor * resolution, reduced.shape[0] * factor * resolution)
    rgba = np.zeros((*reduced.shape, 4), dtype=np.uint8)
    rgba[..., 0] = 255
    rgba[..., 1] = np.round(120 * (1 - reduced)).astype(np.uint8)
    rgba[..., 3] = np.round(200 * reduced).astype(np.uint8)
    return np.ascontiguousarray(rgba), *size_m


# A 3D global search's projection: its structure orange (no other layer's colour), drawn alone on the ground.
PROJECTION_RGB = (235, 110, 20)


# A 3D search's candidates, one colour each by rank (the k-th takes the k-th modulo the palette), shared by the
# candidate's axes origin and its scan so the two read as one; none of them the map cloud's or the scan's colours.
CANDIDATE_PALETTE = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240))


def candidate_color(index: int) -> tuple[int, int, int]:
    """The palette colour of the candidate of this rank (0-based)."""
    return CANDIDATE_PALETTE[index % len(CANDIDATE_PALETTE)]


def ray_ground_point(origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """(2,) point where a click's ray meets the ground plane z = 0, or None when it points away from it."""
    o = np.asarray(origin, dtype=float)
    d = np.asarray(direction, dtype=float)
    if abs(d[2]) < 1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    return (o + t * d)[:2]


def pose_from_clicks(first_xy: np.ndarray, second_xy: np.ndarray) -> np.ndarray:
    """(3,) pose at the first click facing the second (RViz's 2D Pose Estimate); heading 0 if they coincide."""
    delta = np.asarray(second_xy, dtype=float) - np.asarray(first_xy, dtype=float)
    yaw = float(np.arctan2(delta[1], delta[0])) if np.hypot(*delta) > 1e-6 else 0.0
    return np.array([first_xy[0], first_xy[1], yaw], dtype=float)


# Colormaps as piecewise-linear RGB stops, evenly spaced over [0, 1].
# Height: viridis sampled at 0, 0.25, 0.5, 0.75, 1 (matplotlib's `_viridis_data`), perceptually even, so
# floors, walls and ceilings read as bands and the red-to-green scan stays distinct on top of it.
HEIGHT_STOPS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], np.float64)
# The map cloud's own: viridis halfway to white. Heights still read as hues, and the scored scan's saturated red /
# amber / green (SCORE_STOPS, drawn larger) stands out on top of it, where full viridis greens hid the good points.
MAP_HEIGHT_STOPS = 0.5 * HEIGHT_STOPS + 0.5 * 255.0
# Score of a scan point: red (bad) -> amber -> green (good), darker than pure so lighting does not wash it out.
SCORE_STOPS = np.array([[215, 25, 28], [240, 170, 20], [26, 170, 65]], np.float64)
# Planarity of an NDT voxel: deep blue (a blob, no preferred plane) -> magenta -> orange -> yellow (a plane), as
# matplotlib's plasma, so voxels stay distinct from the viridis map cloud behind them.
PLANARITY_STOPS = np.array([[13, 8, 135], [156, 23, 158], [237, 121, 83], [240, 249, 33]], np.float64)


def colormap(values: np.ndarray, stops: np.ndarray, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """(N, 3) uint8 colours of `values` mapped linearly from [low, high] onto the stops (clipped at both ends)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    span = high - low
    t = np.clip((v - low) / span, 0.0, 1.0) if span > 0 else np.zeros_like(v)
    t = np.nan_to_num(t, nan=0.0)
    pos = t * (len(stops) - 1)
    lower = np.minimum(pos.astype(np.int64), len(stops) - 2)
    frac = (pos - lower)[:, None]
    return np.round(stops[lower] * (1 - frac) + stops[lower + 1] * frac).astype(np.uint8)


def height_colors(z: np.ndarray, clip_percent: float = 1.0, stops: np.ndarray = HEIGHT_STOPS) -> np.ndarray:
    """(N, 3) uint8 viridis colours of heights z (m) over their [p, 100 - p] percentile range.

    The percentiles keep a few stray points (a bird, a ceiling lamp) from squeezing the whole map into one
    colour; points beyond them take the end colours.
    """
    z = np.asarray(z, dtype=np.float64).reshape(-1)
    if z.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    low, high = np.percentile(z, [clip_percent, 100.0 - clip_percent])
    return colormap(z, stops, float(low), float(high))

"""Which beams of a LaserScan an update uses, and where their endpoints fall on the grid.

Beam selection differs from nav2_amcl on purpose: nav2 steps through all ranges with
step = (count - 1) / (max_beams - 1) and then skips the invalid ones (likelihood_field_model.cpp), so a scan with
many NaN returns (the Olin TurtleBot 4 has 175 of 720 in its first scan) uses far fewer than max_beams beams.
We drop invalid returns first (NaN, inf, below the minimum range, at or beyond the maximum range) and then take
max_beams evenly from what is left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.geometry import compose, inverse, quaternion_to_matrix
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.messages import LaserScan
from prism_loc.numba_switch import NumbaSwitch
from prism_loc.tf_buffer import TfBuffer

_switch = NumbaSwitch("prism_loc.laser2d.beams_numba")
_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


@dataclass
class ScanBeams:
    """The beams used in one update, in the laser frame."""

    ranges: np.ndarray  # (B,) float64, m
    bearings: np.ndarray  # (B,) float64, rad in the laser frame
    range_max: float  # m, the effective maximum range (scan's, capped by laser_max_range)
    range_min: float  # m
    valid_count: int  # valid returns before subsampling
    skipped_invalid: int  # returns dropped as NaN / inf / out of range
    indices: np.ndarray | None = (
        None  # (B,) the beams' positions in the scan (their time is stamp + i * time_increment)
    )

    def points(self) -> np.ndarray:
        """(B, 2) endpoints in the laser frame, m."""
        return np.stack([self.ranges * np.cos(self.bearings), self.ranges * np.sin(self.bearings)], axis=-1)


def effective_range_limits(scan: LaserScan, laser_min_range: float, laser_max_range: float) -> tuple[float, float]:
    """(range_min, range_max): the scan's limits narrowed by the parameters when those are positive (amcl_node.cpp)."""
    range_max = min(float(scan.range_max), laser_max_range) if laser_max_range > 0.0 else float(scan.range_max)
    range_min = max(float(scan.range_min), laser_min_range) if laser_min_range > 0.0 else float(scan.range_min)
    return range_min, range_max


def evenly_spaced(count: int, wanted: int) -> np.ndarray:
    """Indices of `wanted` items spread evenly over `count` (all of them when count <= wanted), first and last kept."""
    if count <= wanted:
        return np.arange(count)
    return (np.arange(wanted, dtype=np.int64) * (count - 1)) // (wanted - 1)


def select_beams(
    scan: LaserScan, max_beams: int, laser_min_range: float, laser_max_range: float, keep_max_range: bool = False
) -> ScanBeams:
    """The valid returns, subsampled to max_beams.

    With `keep_max_range` (the beam model, whose z_max part scores max-range readings) returns at or beyond the
    maximum range and +inf are kept as readings of exactly range_max, as nav2 does; NaN is always dropped.
    """
    range_min, range_max = effective_range_limits(scan, laser_min_range, laser_max_range)
    kernels = _switch.kernels()
    r = scan.ranges
    if kernels is not None and max_beams >= 2 and isinstance(r, np.ndarray) and r.ndim == 1 and r.dtype in _FLOATS:
        # one numba pass for the indices (`beams_numba`, the same integers), then the chosen beams only: angle i is
        # angle_min + increment * i elementwise, so its value does not depend on which others are computed
        chosen, valid_count = kernels.valid_beams(r, range_min, range_max, keep_max_range, max_beams)
        ranges = r[chosen].astype(np.float64)
        if keep_max_range:
            ranges[ranges >= range_max] = range_max  # +inf and beyond the maximum: read as the maximum (no NaN here)
        return ScanBeams(
            ranges=ranges,
            bearings=scan.angle_min + scan.angle_increment * chosen,
            range_max=range_max,
            range_min=range_min,
            valid_count=valid_count,
            skipped_invalid=len(r) - valid_count,
            indices=chosen,
        )
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    angles = scan.angle_min + scan.angle_increment * np.arange(len(ranges))
    with np.errstate(invalid="ignore"):
        in_range = np.isfinite(ranges) & (ranges >= range_min) & (ranges < range_max)
        if keep_max_range:
            at_max = ~np.isnan(ranges) & (ranges >= range_max)
            ranges = np.where(at_max, range_max, ranges)
            in_range |= at_max
    valid = np.flatnonzero(in_range)
    chosen = valid[evenly_spaced(len(valid), max_beams)]
    return ScanBeams(
        ranges=ranges[chosen],
        bearings=angles[chosen],
        range_max=range_max,
        range_min=range_min,
        valid_count=len(valid),
        skipped_invalid=len(ranges) - len(valid),
        indices=chosen,
    )


# The mount of each looked-up transform (its bytes): the same numbers at every scan of a static mount, so the
# rotation matrix is built once, not per scan (issue 22). A dynamic mount gives new bytes, hence a new entry.
_MOUNTS: dict[bytes, tuple[np.ndarray, bool]] = {}
_MOUNTS_KEPT = 64


def laser_mount(tf: TfBuffer, base: str, laser_frame: str, stamp: float, tolerance: float) -> tuple[np.ndarray, bool]:
    """(x, y, yaw) of the laser in the base frame at `stamp`, and whether it is mounted upside down."""
    translation, rotation = tf.lookup(base, laser_frame, stamp, tolerance)
    key = translation.tobytes() + rotation.tobytes()
    mount = _MOUNTS.get(key)
    if mount is None:
        r = quaternion_to_matrix(rotation)
        # The laser's x axis projected on the floor gives its heading; a flipped z axis mirrors the sweep.
        mount = np.array([translation[0], translation[1], np.arctan2(r[1, 0], r[0, 0])]), bool(r[2, 2] < 0.0)
        if len(_MOUNTS) >= _MOUNTS_KEPT:
            _MOUNTS.clear()
        _MOUNTS[key] = mount
    return mount[0].copy(), mount[1]


class GridIndexer:
    """Maps beam endpoints of many poses to flat indices of a grid padded by one border cell.

    The border holds the "off the map" value, so an endpoint anywhere outside the map reads it after a clip,
    with no masks: nav2 scores off-map endpoints at the maximum distance (likelihood_field_model.cpp, MAP_VALID).
    Coordinates are float32 in cell units, accurate to ~1e-4 cell on maps up to 10^4 cells across.
    """

    def __init__(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        self.height = grid.height
        self.width = grid.width
        self.padded_shape = (grid.height + 2, grid.width + 2)
        self._inv_res = 1.0 / grid.resolution
        self._grid_from_map = inverse(grid.origin)

    def pad(self, values: np.ndarray, border: float) -> np.ndarray:
        """(H, W) -> (H + 2, W + 2) with `border` around, flattened."""
        out = np.full(self.padded_shape, border, dtype=values.dtype)
        out[1:-1, 1:-1] = values
        return out.ravel()

    def cell_poses(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, cos, sin) float32 of map-frame poses in padded-cell units."""
        g = compose(self._grid_from_map, poses)
        x = (g[:, 0] * self._inv_res + 1.0).astype(np.float32)
        y = (g[:, 1] * self._inv_res + 1.0).astype(np.float32)
        return x, y, np.cos(g[:, 2]).astype(np.float32), np.sin(g[:, 2]).astype(np.float32)

    def beam_offsets(self, beams: ScanBeams) -> np.ndarray:
        """(B,) complex64 beam endpoints in the laser frame, in cells: bx + i by."""
        return (beams.ranges * self._inv_res * np.exp(1j * beams.bearings)).astype(np.complex64)

    def flat_indices(self, poses: np.ndarray, beams: ScanBeams | np.ndarray) -> np.ndarray:
        """(N, B) int32 indices into a padded table of the endpoints of `beams` (or their `beam_offsets`) seen
        from laser poses (N, 3) in the map frame."""
        beam = self.beam_offsets(beams) if isinstance(beams, ScanBeams) else beams
        g = compose(self._grid_from_map, poses)
        # Endpoint = pose (+) beam as complex numbers: (x + iy) + e^(i yaw) (bx + i by), one multiply-add over
        # N x B complex64 instead of four real passes (measured 2.5x faster for 20000 x 60).
        position = ((g[:, 0] * self._inv_res + 1.0) + 1j * (g[:, 1] * self._inv_res + 1.0)).astype(np.complex64)
        heading = np.exp(1j * g[:, 2]).astype(np.complex64)
        end = np.multiply(heading[:, None], beam[None, :])
        end += position[:, None]
        row = np.clip(end.imag, 0.0, self.height + 1).astype(np.int32)
        col = np.clip(end.real, 0.0, self.width + 1).astype(np.int32)
        row *= self.width + 2
        row += col
        return row


# Endpoints handled per block: a block's complex64, int32 and float32 temporaries (~1 MB) stay in the CPU
# cache, where one N x B pass for 20000 x 720 beams would stream (and first-touch) over 100 MB.
BLOCK_ENDPOINTS = 1 << 16


def particle_blocks(count: int, beams: int) -> list[slice]:
    """Slices of the particle axis, each covering about BLOCK_ENDPOINTS endpoints."""
    step = max(1, BLOCK_ENDPOINTS // max(beams, 1))
    return [slice(start, min(start + step, count)) for start in range(0, count, step)]

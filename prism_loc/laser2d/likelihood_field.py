"""Likelihood-field sensor models: nav2's `likelihood_field` and `likelihood_field_prob` (Thrun et al. table 6.3).

The distance from every cell to the nearest occupied cell comes from scipy's exact Euclidean distance transform
and is capped at laser_likelihood_max_dist, as nav2's map_update_cspace caps occ_dist at max_occ_dist. Per beam
endpoint at distance d from an obstacle nav2 scores

    pz = z_hit * exp(-d^2 / (2 sigma_hit^2)) + z_rand / range_max

(no 1/(sqrt(2 pi) sigma) normalisation, as nav2's comment admits). With `surfaces_only` (laser2d's default,
the parameter field_from_surfaces) d is measured to the occupied cells that face free space, not to any occupied
cell: a return comes from a wall's face, so an endpoint that falls inside a thick wall is as far off as one that
falls short of it. nav2 scores the inside of a wall d = 0, which makes the field one-sided wherever a wall is
thicker than a cell: a cloud spread along a corridor is pulled into the one end wall it sees (tests/
test_laser2d_matrix.py, the corridor: 0.040 -> 0.013 m mean error). The two models differ in how beams combine:
- likelihood_field: p = 1 + sum_beams pz^3, nav2's "ad-hoc weighting scheme ... works well, though"
  (nav2_amcl/src/sensors/laser/likelihood_field_model.cpp; beluga keeps it, beluga/sensor/likelihood_field_model.hpp);
- likelihood_field_prob: log p = sum_beams log pz, with optional beam skipping
  (nav2_amcl/src/sensors/laser/likelihood_field_model_prob.cpp).
Both return log(p) per particle; the filter multiplies weights by p in the log domain.

Everything per cell is precomputed into a padded table (pz^3 or log pz for the scan's range_max), so an update is
one integer gather of N x B float32 values and a row sum.

With numba (a default dependency; absent where it does not import) the transform, gather and sum run fused in
`likelihood_field_numba`, imported on the first update; `use_numba(False)` forces the numpy path, which stays the
reference. The endpoints fall into the same cells either way, but the float64 sums over beams are taken in another
order, so numba and numpy runs may differ in the last bits (~1e-12 relative) and a filter run with one is not
byte-identical to a run with the other. Each is deterministic: same seed, same log, same backend, same bytes.
"""

from __future__ import annotations

from functools import lru_cache
from types import ModuleType
from typing import Protocol

import numpy as np
from scipy import ndimage

from prism_loc.laser2d.scan import GridIndexer, ScanBeams, particle_blocks
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.laser2d.likelihood_field_numba")
# use_numba(True): the likelihood-field models on the numba kernels (the default); False: on the numpy reference
use_numba = _switch.use


def numba_kernels() -> ModuleType | None:
    """The `likelihood_field_numba` module, or None when use_numba(False) is set, numba is not installed, or this
    machine's numpy rounds complex products in a way the kernels do not mirror."""
    if not _switch.enabled or _complex64_multiply_is_fused() is None:
        return None
    return _switch.kernels()


@lru_cache(maxsize=1)
def _complex64_multiply_is_fused() -> bool | None:
    """Whether numpy's complex64 multiply (broadcast as in GridIndexer.flat_indices) rounds like an FMA (its SIMD
    loops) or product by product (its plain loop); None if neither, and then the numpy path runs."""
    rng = np.random.default_rng(0)
    heading = np.exp(1j * rng.uniform(-4.0, 4.0, 16)).astype(np.complex64)[:, None]
    beam = (rng.uniform(0.0, 300.0, 67) * np.exp(1j * rng.uniform(-4.0, 4.0, 67))).astype(np.complex64)[None, :]
    product = np.multiply(heading, beam)
    hr, hi, br, bi = heading.real, heading.imag, beam.real, beam.imag
    fused_re = (hr.astype(np.float64) * br - hi * bi).astype(np.float32)
    fused_im = (hr.astype(np.float64) * bi + hi * br).astype(np.float32)
    if np.array_equal(product.real, fused_re) and np.array_equal(product.imag, fused_im):
        return True
    if np.array_equal(product.real, hr * br - hi * bi) and np.array_equal(product.imag, hr * bi + hi * br):
        return False
    return None


class SensorModel(Protocol):
    """Scores a scan against the map for many poses at once (beluga's "sensor model" named requirement)."""

    def log_likelihood(self, laser_poses: np.ndarray, beams: ScanBeams, converged: bool = False) -> np.ndarray:
        """(N,) float64 log of the weight factor of each laser pose (N, 3) in the map frame."""
        ...


def surface_cells(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool: the occupied cells a beam from the map's free space can end in, those with a free cell among
    their 8 neighbours. An occupied region that touches no free cell at all (drawn inside unknown space, or a map
    without free cells) keeps all its cells, so nothing the map shows is lost."""
    occupied = grid.occupied
    facing = occupied & ndimage.binary_dilation(grid.free, structure=np.ones((3, 3), dtype=bool))
    labels, count = ndimage.label(occupied, structure=np.ones((3, 3), dtype=bool))
    has_face = np.zeros(count + 1, dtype=bool)
    has_face[labels[facing]] = True
    return facing | (occupied & ~has_face[labels])


def obstacle_distance(grid: OccupancyGrid, max_dist: float, surfaces_only: bool = False) -> np.ndarray:
    """(H, W) float32 distance (m) from each cell centre to the nearest occupied cell centre, capped at max_dist;
    with `surfaces_only` to the nearest of the `surface_cells` (inside a wall: the depth below its face)."""
    occupied = surface_cells(grid) if surfaces_only else grid.occupied
    if not occupied.any():
        return np.full(grid.data.shape, max_dist, dtype=np.float32)
    # The EDT measures to the nearest zero of its input: zeros at the occupied cells.
    d = ndimage.distance_transform_edt(~occupied) * grid.resolution
    return np.minimum(d, max_dist).astype(np.float32)


class _EndpointTableModel:
    """Shared part: the distance map, the padded tables per range_max, the endpoint gather."""

    def __init__(
        self,
        grid: OccupancyGrid,
        z_hit: float,
        z_rand: float,
        sigma_hit: float,
        max_dist: float,
        surfaces_only: bool = False,
    ) -> None:
        self.indexer = GridIndexer(grid)
        self.z_hit, self.z_rand, self.sigma_hit, self.max_dist = z_hit, z_rand, sigma_hit, max_dist
        distance = obstacle_distance(grid, max_dist, surfaces_only)
        # The hit part per cell; the border cell is "off the map", scored at the maximum distance as in nav2.
        hit = np.exp(-(distance.astype(np.float64) ** 2) / (2.0 * sigma_hit**2))
        self._hit = self.indexer.pad(hit, float(np.exp(-(max_dist**2) / (2.0 * sigma_hit**2))))
        self.distance = self.indexer.pad(distance, max_dist)
        self._tables: dict[float, np.ndarray] = {}

    def hit_field(self) -> np.ndarray:
        """(H, W) float32 in [0, 1]: exp(-d^2 / 2 sigma_hit^2) per cell, row 0 at the origin (for drawing)."""
        if getattr(self, "_hit_field", None) is None:
            rows, cols = self.indexer.padded_shape
            self._hit_field = self._hit.reshape(rows, cols)[1:-1, 1:-1].astype(np.float32)
        return self._hit_field

    def beam_probability(self, range_max: float) -> np.ndarray:
        """Padded flat table of pz per cell (float64) for scans of this range_max."""
        return self.z_hit * self._hit + self.z_rand / range_max

    def _table(self, range_max: float) -> np.ndarray:
        table = self._tables.get(range_max)
        if table is None:
            if len(self._tables) > 8:  # scans with ever-changing range_max: keep memory bounded
                self._tables.clear()
            table = self._make_table(self.beam_probability(range_max)).astype(np.float32)
            self._tables[range_max] = table
        return table

    def _make_table(self, pz: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _kernel_frame(self) -> np.ndarray:
        """grid_from_map as (x, y, cos, sin, yaw) and 1 / resolution, for likelihood_field_numba._cell_pose."""
        if getattr(self, "_frame", None) is None:
            g = np.asarray(self.indexer._grid_from_map, dtype=float)
            c, s = np.cos(g[..., 2]), np.sin(g[..., 2])  # as geometry.compose takes them
            self._frame = np.array([g[0], g[1], c, s, g[2], self.indexer._inv_res])
        return self._frame

    def _kernel_args(self, laser_poses: np.ndarray, offsets: np.ndarray) -> tuple:
        """The numba kernels' leading arguments: poses, the grid frame, the beams' float32 endpoints in cells."""
        poses = np.ascontiguousarray(laser_poses, dtype=np.float64)
        return poses, self._kernel_frame(), np.ascontiguousarray(offsets.real), np.ascontiguousarray(offsets.imag)

    def _kernel_grid(self) -> tuple[int, int, bool]:
        return self.indexer.height, self.indexer.width, bool(_complex64_multiply_is_fused())

    def _row_sums(self, laser_poses: np.ndarray, beams: ScanBeams, keep: np.ndarray | None = None) -> np.ndarray:
        """(N,) float64 sum over beams (all, or where `keep`) of the table values at the endpoints, block by block."""
        table = self._table(beams.range_max)
        offsets = self.indexer.beam_offsets(beams)
        if keep is not None:
            offsets = offsets[keep]
        kernels = numba_kernels()
        if kernels is not None:
            return kernels.endpoint_sums(*self._kernel_args(laser_poses, offsets), table, *self._kernel_grid())
        out = np.empty(len(laser_poses))
        for block in particle_blocks(len(laser_poses), len(offsets)):
            out[block] = np.take(table, self.indexer.flat_indices(laser_poses[block], offsets)).sum(
                axis=1, dtype=np.float64
            )
        return out


class LikelihoodFieldModel(_EndpointTableModel):
    """nav2's `likelihood_field`: p = 1 + sum pz^3."""

    def _make_table(self, pz: np.ndarray) -> np.ndarray:
        return pz**3

    def log_likelihood(self, laser_poses: np.ndarray, beams: ScanBeams, converged: bool = False) -> np.ndarray:
        if len(beams.ranges) == 0:
            return np.zeros(len(laser_poses))
        return np.log1p(self._row_sums(laser_poses, beams))


class LikelihoodFieldProbModel(_EndpointTableModel):
    """nav2's `likelihood_field_prob`: log p = sum log pz, skipping beams most particles find unexplained."""

    def __init__(
        self,
        grid: OccupancyGrid,
        z_hit: float,
        z_rand: float,
        sigma_hit: float,
        max_dist: float,
        do_beamskip: bool = False,
        beam_skip_distance: float = 0.5,
        beam_skip_threshold: float = 0.3,
        beam_skip_error_threshold: float = 0.9,
        importance_factor: float = 1.0,
        surfaces_only: bool = False,
    ) -> None:
        super().__init__(grid, z_hit, z_rand, sigma_hit, max_dist, surfaces_only)
        self.importance_factor = importance_factor
        self.do_beamskip = do_beamskip
        self.beam_skip_threshold = beam_skip_threshold
        self.beam_skip_error_threshold = beam_skip_error_threshold
        # A beam "agrees" with the map when its endpoint lies within beam_skip_distance of an obstacle; off-map
        # endpoints never agree (nav2 counts obs_count only for MAP_VALID cells).
        agree = self.distance < beam_skip_distance
        agree.reshape(self.indexer.padded_shape)[[0, -1], :] = False
        agree.reshape(self.indexer.padded_shape)[:, [0, -1]] = False
        self._agree = agree
        self.last_skipped_beams = 0
        self.last_skip_fell_back = False

    def _make_table(self, pz: np.ndarray) -> np.ndarray:
        # nav2: log_p += log(pz) * importance_factor ("According to Probabilistic Robotics, 6.3.4").
        # A zero pz (z_rand = 0 and an endpoint far beyond sigma_hit) would make log p -inf for every particle.
        return np.log(np.maximum(pz, 1e-300)) * self.importance_factor

    def log_likelihood(self, laser_poses: np.ndarray, beams: ScanBeams, converged: bool = False) -> np.ndarray:
        self.last_skipped_beams, self.last_skip_fell_back = 0, False
        if len(beams.ranges) == 0:
            return np.zeros(len(laser_poses))
        # nav2 skips beams only once the filter has converged (pf_update_converged: all particles within 0.5 m).
        if not (self.do_beamskip and converged):
            return self._row_sums(laser_poses, beams)
        # First pass: per beam, how many particles see its endpoint near an obstacle.
        offsets = self.indexer.beam_offsets(beams)
        kernels = numba_kernels()
        if kernels is not None:
            poses, frame, bx, by = self._kernel_args(laser_poses, offsets)
            cells = kernels.cell_poses(poses, frame)
            agree = kernels.endpoint_counts(*cells, bx, by, self._agree, *self._kernel_grid())
        else:
            agree = np.zeros(len(offsets), dtype=np.int64)
            for block in particle_blocks(len(laser_poses), len(offsets)):
                agree += np.take(self._agree, self.indexer.flat_indices(laser_poses[block], offsets)).sum(axis=0)
        keep = agree / len(laser_poses) > self.beam_skip_threshold
        skipped = int(len(keep) - keep.sum())
        if skipped >= len(keep) * self.beam_skip_error_threshold:
            # "Over x% of the observations were not in the map - pf may have converged to wrong pose -
            # integrating all observations" (nav2): fall back to every beam.
            self.last_skip_fell_back = True
            return self._row_sums(laser_poses, beams)
        self.last_skipped_beams = skipped
        return self._row_sums(laser_poses, beams, keep)

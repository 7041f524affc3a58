"""One scan, no prior: level it on its floor, project it, branch-and-bound it over the map's projection, then
refine every candidate by 6-DoF NDT and rank them by their NDT score.

The 2D search is laser2d's (`prism_loc.relocalization.BranchAndBoundMatcher`, Hess et al. 2016) on the derived grid
of `projection.py`: exact over every free cell and heading, so the right place is among its top-K whenever the
projection of the scan looks most like the projection of the map there. It returns the levelled sensor's x, y and
yaw; z is the map's ground under it plus the sensor's height over its floor, roll and pitch come from the
levelling. NDT registration (Magnusson 2009, `prism_loc.ndt.registration`) then fits all six degrees of freedom
against the 3D map, from which the projection threw the heights away, and its score per point ranks the candidates:
two places whose walls project alike rarely also agree in 3D (windows, roofs, the ground's slope).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from prism_loc.cloud import random_subsample, voxel_downsample
from prism_loc.geometry import wrap_angle
from prism_loc.global3d.levelling import Levelling, level_scan
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.global3d.projection import project_map, project_scan
from prism_loc.ndt import NdtVoxelMap, gauss_constants
from prism_loc.ndt.registration import NdtRegistrationParams, register
from prism_loc.relocalization.bbs import BranchAndBoundMatcher, MatchResult

if TYPE_CHECKING:  # the ground grid is ndt3d's, which imports this package: no import at run time
    from prism_loc.ndt3d.ground import GroundGrid

NDT_LEAF = 0.3  # m, voxel filter of the scan before the draw of reloc3d_scan_points (ndt3d's scan_leaf_size)
MIN_PROJECTED_POINTS = 10  # fewer scan points in the band: the 2D search has nothing to match (as laser2d's)


@dataclass
class Candidates3d:
    """A search's candidates, best NDT score first."""

    transforms: np.ndarray  # (K, 4, 4) map <- base, refined
    fits: np.ndarray  # (K,) NDT score per point over the best a point can score (-d1), ~1 at the voxel means
    bbs_scores: np.ndarray  # (K,) the 2D search's mean per-point score of each, [0, 1]
    match: MatchResult | None  # the 2D search (None: the scan had too few points in the band)
    levelling: Levelling
    projected_points: int  # scan points in the band
    points_scored: int  # scan points each candidate's fit is the mean over
    search_time_s: float  # levelling, 2D search and refinement

    @property
    def planar(self) -> np.ndarray:
        """(K, 3) x, y, yaw of the candidates (yaw of the base's x axis on the map plane)."""
        return planar_of(self.transforms)


def planar_of(transforms: np.ndarray) -> np.ndarray:
    """(K, 3) x, y, yaw of (K, 4, 4) map <- base transforms."""
    t = np.asarray(transforms, dtype=float).reshape(-1, 4, 4)
    return np.stack([t[:, 0, 3], t[:, 1, 3], np.arctan2(t[:, 1, 0], t[:, 0, 0])], axis=-1)


class GlobalSearch3d:
    """The map's projection and its branch-and-bound tables, built once; `search(points)` per scan."""

    def __init__(
        self, params: Relocalization3dParams, map_points: np.ndarray, ground: GroundGrid, ndt_map: NdtVoxelMap
    ) -> None:
        start = time.perf_counter()
        self.params, self.ground, self.ndt_map = params, ground, ndt_map
        band = (params.reloc3d_band_low, params.reloc3d_band_high)
        self.grid = project_map(map_points, ground, params.reloc3d_grid_resolution, band)
        self.matcher = BranchAndBoundMatcher(params, self.grid)
        self.d1 = gauss_constants(ndt_map.resolution)[0]
        self.build_time_s = time.perf_counter() - start

    def ndt_points(self, points_base: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(M, 3) the scan's points NDT refines with: a 0.3 m voxel filter, then reloc3d_scan_points at random."""
        pts = np.asarray(points_base, dtype=float).reshape(-1, 3)
        pts = pts[voxel_downsample(pts, NDT_LEAF)]
        return pts[random_subsample(len(pts), self.params.reloc3d_scan_points, rng)]

    def refine(self, points: np.ndarray, transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 4, 4) NDT-registered transforms from (K, 4, 4) starts and their (K,) scores per point."""
        settings = NdtRegistrationParams(max_iterations=self.params.reloc3d_ndt_iterations, neighbours=7)
        out, fits = np.empty_like(transforms), np.empty(len(transforms))
        for k, start in enumerate(transforms):  # K candidates (<= 50), each a vectorised registration
            reg = register(self.ndt_map, points, start, settings)
            out[k], fits[k] = reg.transform, reg.score / max(len(points), 1) / (-self.d1)
        return out, fits

    def search(self, points_base: np.ndarray, sensor_offset: np.ndarray, rng: np.random.Generator) -> Candidates3d:
        """Candidates for the base-frame scan (M, 3) m; `sensor_offset` (3,) m, the sensor's origin in the base
        frame (the levelling measures its height over the floor)."""
        start = time.perf_counter()
        p = self.params
        pts = np.asarray(points_base, dtype=float).reshape(-1, 3)
        offset = np.asarray(sensor_offset, dtype=float).reshape(3)
        levelling = level_scan(pts - offset, rng, fallback_height=float(offset[2]))
        levelled = levelling.level(pts - offset)
        flat = project_scan(levelled, (p.reloc3d_band_low, p.reloc3d_band_high))
        empty = np.zeros((0, 4, 4))
        if len(flat) < MIN_PROJECTED_POINTS:
            took = time.perf_counter() - start
            return Candidates3d(empty, np.zeros(0), np.zeros(0), None, levelling, len(flat), 0, took)
        match = self.matcher.match(flat)
        poses = match.poses  # (K, 3) of the levelled sensor frame
        # map <- base = [Rz(yaw), (x, y, ground + height)] [R_level, -R_level offset]
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        rz = np.zeros((len(poses), 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        sensor = np.column_stack([poses[:, :2], self.ground.height_at(poses[:, :2]) + levelling.height])
        starts = np.tile(np.eye(4), (len(poses), 1, 1))
        starts[:, :3, :3] = rz @ levelling.rotation
        starts[:, :3, 3] = sensor - starts[:, :3, :3] @ offset
        ndt_points = self.ndt_points(pts, rng)
        transforms, fits = self.refine(ndt_points, starts)
        keep = distinct(planar_of(transforms), fits, p.bbs_separation_distance, p.bbs_separation_angle)
        took = time.perf_counter() - start
        return Candidates3d(
            transforms[keep], fits[keep], match.scores[keep], match, levelling, len(flat), len(ndt_points), took
        )


def distinct(planar: np.ndarray, fits: np.ndarray, distance: float, angle: float) -> np.ndarray:
    """Indices of the best-fitting poses, best first, dropping any within `distance` m and `angle` rad of a better
    one: refinement can pull two 2D candidates onto one pose (greedy non-maximum suppression, as candidates.py)."""
    kept: list[int] = []
    for k in np.argsort(-fits, kind="stable"):  # K <= 50 candidates
        near = [
            np.hypot(*(planar[k, :2] - planar[j, :2])) < distance
            and abs(wrap_angle(planar[k, 2] - planar[j, 2])) < angle
            for j in kept
        ]
        if not any(near):
            kept.append(int(k))
    return np.array(kept, dtype=np.int64)

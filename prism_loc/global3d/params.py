"""The tuning surface of 3D global localization: the shared branch-and-bound search (`bbs_*`, declared once in
`prism_loc.relocalization.params.GlobalSearchParams`) with 3D defaults, plus the projection and NDT fields.

Why the defaults differ from laser2d's: the search grid is a projection at `reloc3d_grid_resolution` (0.2 m, not a
0.05 m Nav2 map), so the scan voxel and the likelihood field widen with it; a projected 3D scan is less exact than
a 2D one (the band slices walls at slightly different heights on a slope), so a lower floor (`bbs_min_score`) and
more candidates go to the NDT refinement, which decides; 3D scans tell more per scan, so fewer counted scans
commit, with more motion between them (0.5 m: two counted scans see the structure from places that differ).
`bbs_min_score_ratio` is laser2d's 0.8 (it was 0.6 while the scan's band was cut above one floor plane and the
truth scored 0.34-0.96; above the scan's local floor it scores 0.73-0.99, and 0.8 ends a 100 m x 100 m search
after 1.1 million nodes instead of 3.5: `benchmarks/global3d.py --large`).
"""

from __future__ import annotations

from dataclasses import dataclass

from prism_loc import params as P
from prism_loc.relocalization.params import GlobalSearchParams

_GROUP = "relocalization"
_BASE = GlobalSearchParams


@dataclass(frozen=True)
class Relocalization3dParams(GlobalSearchParams):
    bbs_scan_voxel: float = P.with_default(_BASE, "bbs_scan_voxel", 0.2)
    bbs_max_points: int = P.with_default(_BASE, "bbs_max_points", 200)
    bbs_likelihood_std: float = P.with_default(_BASE, "bbs_likelihood_std", 0.3)
    bbs_top_k: int = P.with_default(_BASE, "bbs_top_k", 10)
    bbs_min_score: float = P.with_default(_BASE, "bbs_min_score", 0.3)
    bbs_verify_scans: int = P.with_default(_BASE, "bbs_verify_scans", 4)
    bbs_verify_max_scans: int = P.with_default(_BASE, "bbs_verify_max_scans", 30)
    bbs_verify_min_translation: float = P.with_default(_BASE, "bbs_verify_min_translation", 0.5)
    bbs_verify_temperature: float = P.with_default(_BASE, "bbs_verify_temperature", 10.0)
    reloc3d_grid_resolution: float = P.param(
        0.2,
        doc="cell of the 2D projection of the map's structure the search runs on",
        group=_GROUP,
        unit="m",
        low=0.05,
        high=2.0,
        step=0.05,
    )
    reloc3d_band_low: float = P.param(
        0.5,
        doc="bottom of the height band above the ground projected for the search (above kerbs, crates, the "
        "ground's own noise)",
        group=_GROUP,
        unit="m",
        low=0.0,
        high=20.0,
        step=0.05,
    )
    reloc3d_band_high: float = P.param(
        2.5,
        doc="top of the height band above the ground projected for the search (below ceilings and tree crowns)",
        group=_GROUP,
        unit="m",
        low=0.1,
        high=50.0,
        step=0.05,
    )
    reloc3d_scan_points: int = P.param(
        400,
        doc="points of the scan (after a 0.3 m voxel filter, drawn at random) each candidate is NDT-registered "
        "and scored with",
        group=_GROUP,
        low=30,
        high=20_000,
        step=10,
    )
    reloc3d_ndt_iterations: int = P.param(
        15,
        doc="Newton iterations of the 6-DoF NDT refinement of each candidate (at the search and each counted scan)",
        group=_GROUP,
        low=1,
        high=100,
        step=1,
    )
    reloc3d_evidence_memory: float = P.param(
        1.0,
        doc="share of the hypotheses' summed evidence a counted scan keeps before adding its own (1: every scan "
        "summed, as laser2d; lower caps a map error repeated in every scan, and a real cue too: 0.5 and 0.8 never "
        "commit in tests/room3d.py's pillar room)",
        group=_GROUP,
        low=0.0,
        high=1.0,
        step=0.05,
    )
    reloc3d_min_fit: float = P.param(
        0.35,
        doc="NDT score per point (over the best a point can score) a hypothesis needs to be committed: a lone "
        "candidate must still match",
        group=_GROUP,
        low=0.0,
        high=2.0,
        step=0.01,
    )

    def __post_init__(self) -> None:
        P.validate(self)
        if self.reloc3d_band_high <= self.reloc3d_band_low:
            from prism_loc.errors import UserError

            raise UserError(
                f"reloc3d_band_high ({self.reloc3d_band_high}) must exceed reloc3d_band_low ({self.reloc3d_band_low})"
            )

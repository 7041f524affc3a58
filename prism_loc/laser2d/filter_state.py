"""laser2d's filter state: the shared MCL `FilterState` plus nav2's convergence flag, the last update's beam
endpoints and the raw scan drawn before a pose (what snapshot() copies), and its counters at their start."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.mcl.filter import FilterState


@dataclass
class Laser2dFilter(FilterState):
    """The shared filter state plus laser2d's own: what snapshot() copies."""

    converged: bool = False  # nav2's pf->converged, after each resampling: beam skipping waits for it
    scan_points: np.ndarray | None = None  # (M, 2) the last update's beam endpoints in the map frame
    raw_scan: np.ndarray | None = None  # (M, 2) before any pose: the last scan's endpoints in the odom frame


def new_counters() -> dict[str, float]:
    """The diagnostics counters before any scan (NaN: no value yet)."""
    nan = float("nan")
    return dict(
        scans_received=0,
        updates=0,
        gated_scans=0,
        tf_failures=0,
        empty_scans=0,
        zero_likelihood_updates=0,
        random_injected=0,
        ess=nan,
        update_ms=nan,
        clusters=0,
        beams_used=0,
        invalid_returns=0,
        last_scan_stamp=nan,
        last_update_stamp=nan,
        outside_map_fraction=nan,  # of the last update's scan endpoints
    )

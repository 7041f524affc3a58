"""laser2d's side of global relocalization: when the branch-and-bound search runs, and what it is fed.

The search and its verification are `prism_loc.relocalization.GlobalLocalizer`; this module decides when it
runs (started on demand or by `global_localization_at_start`, cancelled by an initial pose, finished by a
commit) and turns a scan's beams into its input. While it runs the particle filter is idle: it has no pose
to track, and a commit re-seeds it around the committed pose (Hess et al. 2016 find the pose, the filter
follows it). An ambiguous verification stays reported, with its candidates following the odometry, until
the user gives an initial pose or starts again: nothing is re-seeded behind the user's back.

The matcher's tables cost 0.07 s for a 30 m x 20 m map and 0.8 s for 100 m x 100 m, so they are built at
the first start, not with every localizer (a session builds one per restart).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.geometry import transform_points
from prism_loc.laser2d.scan import ScanBeams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.relocalization.global_localizer import GlobalLocalizer
from prism_loc.relocalization.params import RelocalizationParams


@dataclass
class _Phase:
    """What snapshot() copies besides the search's own state."""

    active: bool = False  # scans go to the search, not to the filter
    shown: bool = False  # its state is reported (from a start until an initial pose cancels it)
    started: bool = False  # ever started: global_localization_at_start starts it only once


class LaserRelocalization:
    """Runs a `GlobalLocalizer` for a laser2d filter; built lazily, rebuilt when its table parameters change."""

    def __init__(self, params: RelocalizationParams, grid: OccupancyGrid) -> None:
        self._params = params
        self._grid = grid
        self._search: GlobalLocalizer | None = None
        self._phase = _Phase()

    @property
    def active(self) -> bool:
        return self._phase.active

    @property
    def ever_started(self) -> bool:
        return self._phase.started

    @property
    def search(self) -> GlobalLocalizer:
        if self._search is None:
            self._search = GlobalLocalizer(self._params, self._grid)
        return self._search

    def set_params(self, params: RelocalizationParams) -> None:
        self._params = params
        if self._search is not None:
            self._search.set_params(params)

    def start(self, stamp: float) -> None:
        """Search the whole map at the next scan (a prior-free start: every heading, every free cell)."""
        self.search.start(stamp)
        self._phase = _Phase(active=True, shown=True, started=True)

    def cancel(self) -> None:
        """An initial pose overrides the search: it stops and is no longer reported."""
        self._phase.active = self._phase.shown = False

    def add_scan(self, stamp: float, beams: ScanBeams, laser_pose: np.ndarray, odom_pose: np.ndarray) -> str:
        """Feed one scan (its beams in the laser frame, already mirrored and deskewed); the search's status.

        After a commit the search is no longer fed: the filter carries the pose on, and the counts of scans
        used and skipped stay those of the relocalization itself.
        """
        status = self.search.add_scan(stamp, transform_points(laser_pose, beams.points()), odom_pose)
        if status == "committed":
            self._phase.active = False
        return status

    @property
    def committed_pose(self) -> np.ndarray | None:
        return None if self._search is None else self._search.committed_pose

    def fill_state(self, state: EstimatorState) -> None:
        if self._phase.shown and self._search is not None:
            self._search.fill_state(state)

    def snapshot(self) -> dict[str, Any]:
        return {
            "phase": copy.deepcopy(self._phase),
            "search": None if self._search is None else self._search.snapshot(),
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        self._phase = copy.deepcopy(snapshot["phase"])
        # A snapshot from before any start has no search state; the next start() replaces whatever is there.
        if snapshot["search"] is not None:
            self.search.restore(snapshot["search"])

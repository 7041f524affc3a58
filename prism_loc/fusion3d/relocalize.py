"""fusion3d's side of 3D global localization (`prism_loc.global3d`): when the whole map is searched and what a commit
does to the filter.

Searched: on demand (`start_global_localization`, the studio's button, `evaluate --global`); from the first cloud
with `global_localization_at_start` when no initial pose is pending; and, with that flag, when the running filter
is lost: neither NDT nor GNSS corrected it for `global_localization_lost_time` s (every registration refused or
gated out, no fix). The fixes keep their part: a filter started from a fix cancels the search (with RTK the position
is the fix's and the NDT yaw sweep there is faster than a search of the map), and a fused fix keeps the lost clock
from running. The hypotheses move at constant velocity (lidar3d's chaining): before the filter starts there is no
other motion, and after a loss the filter's own is the one that is lost.

A commit before the start is the initializer's initial pose (position and yaw; roll and pitch from gravity) and
velocity (the committed hypothesis's constant velocity: a start at 3 m/s from zero velocity left the filter
behind, its registrations refused, and lost it a second later on the matrix's fast_turns); after it, the running
filter is re-seeded there (`seeding.reseed`), as a click would.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.global3d.relocalization import CloudRelocalization
from prism_loc.messages import PointCloud
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt3d.scan import prepare_cloud

SEARCH_LEAF, SEARCH_MAX_POINTS = 0.1, 30_000  # m, points: the cloud the search levels and projects (as ndt3d's)
GROUND_CELL = 0.5  # m, the ground grid the projection measures heights from (ndt3d's ground_cell_size)


class FusionRelocalization:
    """The search for a fusion3d localizer with a map; its tables are built at the first start."""

    def __init__(self, params: Fusion3dParams, map_points: np.ndarray | None, ndt_map: NdtVoxelMap | None) -> None:
        self.params, self.map_points, self.ndt_map = params, map_points, ndt_map
        self.reloc: CloudRelocalization | None = None
        self._blank: Any = None

    @property
    def available(self) -> bool:
        return self.map_points is not None and self.ndt_map is not None

    @property
    def active(self) -> bool:
        return self.reloc is not None and self.reloc.active

    @property
    def ever_started(self) -> bool:
        return self.reloc is not None and self.reloc.ever_started

    def set_params(self, params: Fusion3dParams, ndt_map: NdtVoxelMap | None) -> None:
        self.params, self.ndt_map = params, ndt_map
        if self.reloc is not None and ndt_map is not None:
            self.reloc.set_params(params, self.reloc.search.ground, ndt_map)

    def start(self, stamp: float) -> None:
        if not self.available:
            return
        if self.reloc is None:
            from prism_loc.ndt3d.ground import GroundGrid  # ndt3d imports global3d: built only when searched

            ground = GroundGrid.build(self.map_points, GROUND_CELL)
            self.reloc = CloudRelocalization(self.params, self.map_points, ground, self.ndt_map)
            self._blank = self.reloc.snapshot()  # what a snapshot from before the first start restores
        self.reloc.start(stamp)

    def cancel(self) -> None:
        if self.reloc is not None:
            self.reloc.cancel()

    def lost(self, seconds_since: dict[str, float], now: float) -> bool:
        """Neither source corrected the running filter for global_localization_lost_time s, nor did a commit
        re-seed it in that time (and recovery is on)."""
        p = self.params
        if not (p.global_localization_at_start and self.available and not self.active):
            return False
        committed = None if self.reloc is None else self.reloc.search.committed_stamp
        since = min(seconds_since["ndt"], seconds_since["gnss"], np.inf if committed is None else now - committed)
        return since >= p.global_localization_lost_time

    def add_cloud(self, cloud: PointCloud, mount, rng: np.random.Generator) -> np.ndarray | None:
        """Feed one cloud (mount: base_link <- cloud frame); the committed map <- base_link (4, 4), else None."""
        p = self.params
        prepared = prepare_cloud(cloud, mount, min_range=p.ndt_min_range, max_range=p.ndt_max_range,
                                 min_height=-np.inf, max_height=np.inf, leaf_size=SEARCH_LEAF,
                                 max_points=SEARCH_MAX_POINTS, rng=rng, motion=None)  # fmt: skip
        return self.reloc.add_cloud(float(cloud.stamp), prepared.points, np.asarray(mount[0]), None, rng)

    @property
    def committed_velocity(self) -> np.ndarray | None:
        """(3,) m/s, map frame: the committed hypothesis's constant velocity (None before a commit)."""
        return None if self.reloc is None else self.reloc.search.committed_velocity

    @property
    def status(self) -> str:
        return "" if self.reloc is None else self.reloc.search.status

    def fill_state(self, state: EstimatorState) -> None:
        if self.reloc is not None:
            self.reloc.fill_state(state)

    def snapshot(self) -> Any:
        return None if self.reloc is None else self.reloc.snapshot()

    def restore(self, snapshot: Any) -> None:
        if snapshot is None and self.reloc is None:
            return
        if self.reloc is None:
            self.start(float("nan"))
        self.reloc.restore(self._blank if snapshot is None else copy.deepcopy(snapshot))

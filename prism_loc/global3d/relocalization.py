"""A 3D backend's side of global localization: when the search runs and what it is fed (laser2d's relocalize.py
for clouds), shared by ndt3d (with its odometry) and lidar3d (without). The search and its verification are
`GlobalLocalizer3d`.

It runs on demand (`start_global_localization`, the studio's button, `evaluate --global`) or from the first cloud
with `global_localization_at_start`, is cancelled by an initial pose, and ends at a commit, which seeds the backend
at the committed pose as an initial pose would. While it runs the backend is idle (it has no pose to track). An
ambiguous verification stays reported, its hypotheses following the odometry (or their constant velocities), until
the user gives an initial pose or starts again: nothing is seeded behind the user's back. The projection and the
search's tables are built at the first start (0.5 s for the 40 m x 32 m matrix worlds), not with every localizer.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.global3d.global_localizer import GlobalLocalizer3d
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.ndt import NdtVoxelMap

if TYPE_CHECKING:  # ndt3d imports this module
    from prism_loc.ndt3d.ground import GroundGrid


@dataclass
class _Phase:
    active: bool = False  # clouds go to the search, not to the filter
    shown: bool = False  # its state is reported (from a start until an initial pose cancels it)
    started: bool = False  # ever started: global_localization_at_start starts it only once


def planar_matrix(pose: np.ndarray) -> np.ndarray:
    """(4, 4) of a planar pose (3,) x, y, yaw: the odometry's pose as a rigid transform."""
    x, y, yaw = (float(v) for v in pose)
    m = np.eye(4)
    m[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    m[:2, 3] = x, y
    return m


class CloudRelocalization:
    """A `GlobalLocalizer3d` run for a backend on a cloud map."""

    def __init__(
        self, params: Relocalization3dParams, map_points: np.ndarray, ground: GroundGrid, ndt_map: NdtVoxelMap
    ) -> None:
        self.search = GlobalLocalizer3d(params, map_points, ground, ndt_map)
        self._phase = _Phase()

    @property
    def active(self) -> bool:
        return self._phase.active

    @property
    def ever_started(self) -> bool:
        return self._phase.started

    def set_params(self, params: Relocalization3dParams, ground: GroundGrid, ndt_map: NdtVoxelMap) -> None:
        self.search.set_params(params, ground, ndt_map)

    def start(self, stamp: float) -> None:
        self.search.start(stamp)
        self._phase = _Phase(active=True, shown=True, started=True)

    def cancel(self) -> None:
        self._phase.active = self._phase.shown = False

    def add_cloud(
        self, stamp: float, points_base: np.ndarray, sensor_offset: np.ndarray, odom_pose: np.ndarray | None, rng
    ) -> np.ndarray | None:
        """Feed one cloud (base frame, deskewed) with the odometry pose (3,) at its stamp (None: no odometry); the
        committed map <- base transform (4, 4) when this cloud committed, else None."""
        odom = None if odom_pose is None else planar_matrix(odom_pose)
        status = self.search.add_scan(stamp, points_base, sensor_offset, odom, rng)
        if status != "committed":
            return None
        self._phase.active = False
        return self.search.committed_transform

    def fill_state(self, state: EstimatorState) -> None:
        if self._phase.shown:
            self.search.fill_state(state)

    def snapshot(self) -> dict[str, Any]:
        return {"phase": copy.deepcopy(self._phase), "search": self.search.snapshot()}

    def restore(self, snapshot: dict[str, Any]) -> None:
        self._phase = copy.deepcopy(snapshot["phase"])
        self.search.restore(snapshot["search"])

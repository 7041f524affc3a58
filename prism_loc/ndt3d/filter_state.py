"""ndt3d's filter state: the shared MCL `FilterState` plus the full pose on the ground, the last scored cloud, the
input clock and the cloud stamps for the input rate (what snapshot() copies), and its counters at their start."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from prism_loc.mcl.filter import FilterState

RATE_WINDOW = 10  # clouds over which input_rate_hz is measured


@dataclass
class Ndt3dFilter(FilterState):
    """The shared filter state plus ndt3d's own: what snapshot() copies."""

    position: np.ndarray | None = None  # (3,)
    orientation: np.ndarray | None = None  # (4,)
    roll_pitch: tuple[float, float] = (0.0, 0.0)  # rad, of the estimate on the ground
    pose_covariance: np.ndarray | None = None  # (6, 6)
    cloud: dict[str, np.ndarray] | None = None  # drawables["cloud"] of the last update
    clock: float = float("nan")  # s, newest stamp of any input
    cloud_stamps: deque = field(default_factory=lambda: deque(maxlen=RATE_WINDOW))


def new_counters() -> dict[str, float]:
    """The diagnostics counters before any cloud (NaN: no value yet)."""
    nan = float("nan")
    return dict(
        clouds_received=0,
        updates=0,
        gated_clouds=0,
        tf_failures=0,
        empty_clouds=0,
        random_injected=0,
        n_eff=nan,
        update_ms=nan,
        points_used=0,
        points_received=0,
        points_cropped=0,
        ground_points_left_out=0,
        ground_share=nan,
        deskewed=0.0,
        mean_point_score=nan,
        last_update_stamp=nan,
    )

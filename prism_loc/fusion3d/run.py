"""What changes while fusion3d runs (`Run`, the one object `snapshot()` copies) and the pending IMU intervals'
batch propagation that every reader of the filter goes through first."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from prism_loc.fusion3d.corrections import CorrectionRecord
from prism_loc.fusion3d.eskf import Eskf
from prism_loc.fusion3d.gate import LockoutGuard
from prism_loc.fusion3d.gnss import Datum
from prism_loc.fusion3d.initialization import Initializer
from prism_loc.fusion3d.refusals import RefusalWindow

IMU_RATE_WINDOW = 200  # IMU samples over which imu_rate_hz is measured


@dataclass
class Run:
    """Everything that changes while the filter runs: what snapshot() copies."""

    filter: Eskf | None = None
    initializer: Initializer | None = None
    imu_stamp: float | None = None
    imu_sample: tuple[np.ndarray, np.ndarray] | None = None  # (accel, gyro) of the previous sample
    # the IMU intervals not yet propagated (propagated()): (previous accel, gyro, accel, gyro, dt) each
    pending: list = field(default_factory=list)
    datum: Datum | None = None
    mount: tuple[np.ndarray, np.ndarray] | None = None  # (t, q) base_link <- imu, fixed at the start
    stamp: float | None = None
    yaw_source: str = ""
    level: str = "OK"
    message: str = ""
    counters: dict[str, float] = field(default_factory=dict)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    guard: LockoutGuard = field(default_factory=LockoutGuard)
    imu_stamps: deque = field(default_factory=lambda: deque(maxlen=IMU_RATE_WINDOW))
    record: CorrectionRecord = field(default_factory=CorrectionRecord)  # the series, the seconds since corrections
    # the last registration's transform and base_link points, from which its points in the map and their values
    # (drawables["cloud"]) are computed when drawn
    cloud: dict[str, np.ndarray] | None = None
    sweeps: int = 0  # NDT yaw sweeps tried
    refusals: RefusalWindow = field(default_factory=RefusalWindow)  # the recent share of refused corrections
    datum_source: str = "parameters"  # or localizer.FIRST_FIX_DATUM
    started_moving: bool = False  # the first state came from a steady drive, not rest (no gyro bias from it)
    datum_error: str = ""  # why the last good fix was refused for its distance from the datum ("" when it was not)


def propagated(r: Run) -> Eskf:
    """The running filter with every pending IMU interval propagated (one `propagate_batch`)."""
    if r.pending:
        prev_accels, prev_gyros, accels, gyros, dts = zip(*r.pending, strict=True)
        r.pending.clear()
        # each interval's mid-point sample, 0.5 (previous + this), in one product per axis: the same numbers
        accel = 0.5 * (np.array(prev_accels) + np.array(accels))
        gyro = 0.5 * (np.array(prev_gyros) + np.array(gyros))
        r.filter.propagate_batch(accel, gyro, np.array(dts))
    return r.filter

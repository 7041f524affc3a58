"""The record of fusion3d's corrections, for the studio's plots over time (`state().series`) and its GNSS layers.

Three bounded `Record`s: "gnss" and "ndt", a row per gated correction (CORRECTION_COLUMNS; a fix's position after
them), and "filter", a row every SAMPLE_PERIOD_S of filter time with the IMU biases and the seconds since each
source's last fused correction (SAMPLE_COLUMNS). The record lives in the localizer's run state, so a snapshot copies
it (`Record` shares its sealed rows between copies).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from prism_loc.evaluation.history import Record
from prism_loc.fusion3d.eskf import NominalState
from prism_loc.fusion3d.gate import GateResult

GNSS_MARKERS = 300  # recent fixes drawn as markers (the track is drawn through every recorded one)
# One row per gated correction: the squared Mahalanobis distance of its innovation, the gate's chi-square threshold
# at gate_probability and its degrees of freedom (NaN when refused before the gate: an NDT registration that did not
# converge or scored low), whether it was fused (1) and whether ungated by the lock-out guard (1).
CORRECTION_COLUMNS = ("stamp", "mahalanobis_squared", "threshold", "dof", "accepted", "forced")
GNSS_COLUMNS = (*CORRECTION_COLUMNS, "x", "y", "z")  # m, the fix (antenna) in the map frame (ENU)
SAMPLE_COLUMNS = ("stamp", "accel_bias_x", "accel_bias_y", "accel_bias_z", "gyro_bias_x", "gyro_bias_y",
                  "gyro_bias_z", "seconds_since_gnss_correction", "seconds_since_ndt_correction")  # fmt: skip
SAMPLE_PERIOD_S = 0.1  # s of filter time between rows of the "filter" series
RECORD_ROWS = 36_000  # rows kept per series: an hour of 10 Hz NDT corrections or of samples


@dataclass
class CorrectionRecord:
    """Every gated correction, the filter's samples, and the clocks of seconds since each source ("gnss", "ndt")."""

    gnss: Record = field(default_factory=lambda: Record(GNSS_COLUMNS, RECORD_ROWS))  # every gated fix
    ndt: Record = field(default_factory=lambda: Record(CORRECTION_COLUMNS, RECORD_ROWS))  # every registration
    samples: Record = field(default_factory=lambda: Record(SAMPLE_COLUMNS, RECORD_ROWS))  # biases, seconds since
    next_sample: float = -math.inf  # s, filter time of the next row of `samples`
    started_at: float | None = None  # s, the filter's first stamp
    last_ndt: float | None = None  # s, filter time of the last fused registration
    last_gnss: float | None = None  # s, filter time of the last fused fix
    closed_gap: dict[str, float] = field(default_factory=dict)  # s, source -> the gap its last correction closed

    def gated(
        self,
        source: str,
        stamp: float,
        checked: GateResult | None,
        accepted: bool,
        forced: bool,
        position: np.ndarray | None = None,
    ) -> None:
        """A row of the `source` series (CORRECTION_COLUMNS; a fix's position (3,) m after them); NaN gate numbers
        for a registration refused before the gate."""
        gate_numbers = (
            (math.nan,) * 3 if checked is None else (checked.mahalanobis_squared, checked.threshold, checked.dof)
        )
        row = (stamp, *gate_numbers, float(accepted), float(forced))
        if source == "gnss":
            self.gnss.append(*row, *np.asarray(position, dtype=float))
        else:
            self.ndt.append(*row)

    def corrected(self, source: str, now: float | None) -> None:
        """A fused correction of `source` at the filter's time `now`: the gap it closes is kept (for the samples),
        then the clock of seconds since it restarts."""
        self.closed_gap[source] = self.seconds_since(now)[source]
        if source == "gnss":
            self.last_gnss = now
        else:
            self.last_ndt = now

    def sample_if_due(self, now: float, state: NominalState) -> None:
        """A row of the "filter" series (SAMPLE_COLUMNS) at the filter's time `now` once SAMPLE_PERIOD_S passed.

        Its seconds since each correction are the sawtooth's envelope: the time since the last correction or, when
        longer, the gap that correction closed. Steady, that is the corrections' period (0.2 s for 5 Hz fixes); in an
        outage it climbs with the time since, until a correction comes and the next closes a short gap. The sawtooth
        itself, sampled at 10 Hz, would alias into zigzags between 0.1 and 0.2 s."""
        if now < self.next_sample:
            return
        since = self.seconds_since(now)
        held = {key: max(value, self.closed_gap.get(key, 0.0)) for key, value in since.items()}
        self.samples.append(now, *state.accel_bias, *state.gyro_bias, held["gnss"], held["ndt"])
        self.next_sample = now + SAMPLE_PERIOD_S

    def seconds_since(self, now: float | None) -> dict[str, float]:
        """Filter seconds since the last fused correction of each source ("gnss", "ndt"), from the filter's start
        when none came yet (0 before it)."""
        now = now if now is not None else 0.0
        since = {}
        for key, last in (("ndt", self.last_ndt), ("gnss", self.last_gnss)):
            ref = last if last is not None else self.started_at
            since[key] = float(now - ref) if ref is not None else 0.0
        return since

    def series(self) -> dict[str, Record]:
        """Copies of the records for `state().series`: O(chunk) each (Record shares its sealed rows)."""
        return {"gnss": copy.deepcopy(self.gnss), "ndt": copy.deepcopy(self.ndt), "filter": copy.deepcopy(self.samples)}

    def gnss_drawables(self) -> dict[str, Any]:
        """The last GNSS_MARKERS fixes as "markers" (values 1 fused, 0 rejected) and the "track" through all of them;
        empty before the first gated fix."""
        if not len(self.gnss):
            return {}
        table = self.gnss.table()  # read-only, rebuilt once per fix: views of it cost nothing per state()
        points = table[:, len(CORRECTION_COLUMNS) :]
        accepted = table[-GNSS_MARKERS:, CORRECTION_COLUMNS.index("accepted")]
        return {"markers": {"points": points[-GNSS_MARKERS:], "values": accepted}, "track": {"points": points}}

"""Plots over time of what a backend records in `state.series` (`prism_loc.backend.EstimatorState`).

Generic by column, as the layers are by drawable kind: a series with `mahalanobis_squared` is a source of gated
corrections (fusion3d: "gnss", "ndt"), one with `accel_bias_*` / `gyro_bias_*` holds IMU biases, one with
`seconds_since_*_correction` the time since each correction. A backend that records none (laser2d, ndt3d) gets
none of these plots: they stay hidden.

The innovation plot shows each correction's normalised innovation squared d^2 / dof (NIS per degree of freedom:
mean 1 for a consistent filter, Bar-Shalom, Li, Kirubarajan 2001 sec. 5.4.2) on a log axis, with the gate
chi2.ppf(gate_probability, dof) / dof of each source drawn as its own line and the rejected corrections as red
points: what lies above a source's gate line was refused. The data functions are pure (tested without a browser);
`SeriesPlots` owns the uPlot handles.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# source key -> (label, colour); the order of the innovation plot's series
SOURCES = {"gnss": ("GNSS", "#00aa50"), "ndt": ("NDT", "#1e5aff")}
REJECTED_HEX = "#dc143c"
AXIS_HEX = ("#dc143c", "#00aa50", "#1e5aff")  # x y z
GYRO_SCALE = 1e3  # rad/s -> mrad/s: the biases are ~1e-3 rad/s


def _columns(series: dict[str, Any], key: str) -> dict[str, np.ndarray] | None:
    record = (series or {}).get(key)
    return None if record is None or len(record) == 0 else record.arrays()


def _on(t: np.ndarray, stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """`values` at their `stamps` on the sorted union `t`, NaN at the other times."""
    out = np.full(len(t), np.nan)
    out[np.searchsorted(t, stamps)] = values
    return out


def _held(t: np.ndarray, stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The last value at or before each time of `t` (a gate holds until the next correction; before the first, the
    first: the gate is a parameter's, in force all along). A line without NaN: uPlot 1.6 draws a NaN on a log axis
    as a vertical stroke."""
    index = np.searchsorted(stamps, t, side="right") - 1
    return values[np.maximum(index, 0)]


def innovation_data(series: dict[str, Any], start: float) -> tuple[np.ndarray, ...] | None:
    """(t s from `start`, then per source of SOURCES: d^2 / dof, gate / dof; then the rejected ones' d^2 / dof) on
    the union of the corrections' stamps; None below two distinct stamps. Registrations refused before the gate
    (NaN d^2) are not drawn."""
    sources = {}
    for key in SOURCES:
        columns = _columns(series, key)
        if columns is not None and "mahalanobis_squared" in columns:
            gated = np.isfinite(columns["mahalanobis_squared"])
            sources[key] = {name: values[gated] for name, values in columns.items()}
    stamps = [c["stamp"] for c in sources.values()]
    t = np.unique(np.concatenate(stamps)) if stamps else np.zeros(0)
    if len(t) < 2:
        return None
    out = [t - start]
    rejected = np.full(len(t), np.nan)
    for key in SOURCES:
        c = sources.get(key)
        if c is None:
            out += [np.full(len(t), np.nan)] * 2
            continue
        nis = c["mahalanobis_squared"] / c["dof"]
        out += [_on(t, c["stamp"], nis), _held(t, c["stamp"], c["threshold"] / c["dof"])]
        refused = c["accepted"] == 0.0
        rejected[np.searchsorted(t, c["stamp"][refused])] = nis[refused]
    return (*out, rejected)


def bias_data(series: dict[str, Any], start: float) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] | None:
    """((t, accel bias x y z m/s^2), (t, gyro bias x y z mrad/s)) of the "filter" series; None below two rows."""
    c = _columns(series, "filter")
    if c is None or "accel_bias_x" not in c or len(np.unique(c["stamp"])) < 2:
        return None
    t = c["stamp"] - start
    accel = tuple(c[f"accel_bias_{axis}"] for axis in "xyz")
    gyro = tuple(c[f"gyro_bias_{axis}"] * GYRO_SCALE for axis in "xyz")
    return (t, *accel), (t, *gyro)


def since_data(series: dict[str, Any], start: float) -> tuple[np.ndarray, ...] | None:
    """(t, s since the last GNSS correction, s since the last NDT one) of the "filter" series; None below two rows.

    A source that never corrected (NDT without a map) is left out (NaN): its seconds since the filter's start would
    climb through the whole log and flatten the other's line."""
    c = _columns(series, "filter")
    if c is None or "seconds_since_gnss_correction" not in c or len(np.unique(c["stamp"])) < 2:
        return None
    columns = []
    for key in SOURCES:
        corrections = _columns(series, key)
        ever = corrections is not None and np.any(corrections["accepted"] == 1.0)
        columns.append(c[f"seconds_since_{key}_correction"] if ever else np.full(len(c["stamp"]), np.nan))
    return c["stamp"] - start, *columns


def _points(label: str, color: str, size: float) -> Any:
    import viser.uplot as up

    # width 0: points only (a line through the NaN of the other sources' times would join unrelated corrections)
    return up.Series(label=label, stroke=color, width=0, points=up.Series_Points(show=True, size=size, fill=color))


class SeriesPlots:
    """The innovation, bias and since-correction plots, each hidden until its data has two distinct times (the viser
    1.1.1 uPlot quirk in diagnostics_panel.py)."""

    def __init__(self, gui: Any, decimate: Any) -> None:
        import viser.uplot as up

        self._decimate = decimate
        empty = np.zeros(0)
        x_axis = up.Series(label="t (s)")
        seconds = {"x": up.Scale(time=False), "y": up.Scale(auto=True)}
        innovations = [x_axis]
        for label, color in SOURCES.values():
            innovations += [_points(f"{label} d²/dof", color, 5.0),
                            up.Series(label=f"{label} gate", stroke=color, width=1.5, dash=(6.0, 4.0))]  # fmt: skip
        innovations.append(_points("rejected", REJECTED_HEX, 9.0))
        log = {"x": up.Scale(time=False), "y": up.Scale(distr=3, log=10)}  # NaN (the other sources' times) draws
        self.innovation_plot = gui.add_uplot(
            (empty,) * len(innovations), tuple(innovations), title="innovations: d²/dof, log (gate dashed)",
            height=170, visible=False, scales=log,
        )  # fmt: skip
        xyz = [up.Series(label=axis, stroke=color, width=2) for axis, color in zip("xyz", AXIS_HEX, strict=True)]
        self.accel_plot = gui.add_uplot(
            (empty,) * 4, (x_axis, *xyz), title="accelerometer bias (m/s²)", height=130, visible=False, scales=seconds
        )
        self.gyro_plot = gui.add_uplot(
            (empty,) * 4, (x_axis, *xyz), title="gyro bias (mrad/s)", height=130, visible=False, scales=seconds
        )
        since = [up.Series(label=f"since {label} (s)", stroke=color, width=2) for label, color in SOURCES.values()]
        # log: a 0.1 s and a 0.2 s period stay apart beside an 8 s outage; and viser 1.1.1's uPlot draws nothing at
        # all on a linear axis with a NaN in any series (seen in chromium), as a source that never corrected sends
        self.since_plot = gui.add_uplot(
            (empty,) * 3, (x_axis, *since), title="time since each correction (s, log)", height=130, visible=False,
            scales=log,
        )  # fmt: skip

    @property
    def plots(self) -> tuple[Any, ...]:
        return self.innovation_plot, self.accel_plot, self.gyro_plot, self.since_plot

    def hide(self) -> None:
        for plot in self.plots:
            plot.visible = False

    def update(self, series: dict[str, Any], start: float) -> None:
        biases = bias_data(series, start)
        data = (innovation_data(series, start), *(biases or (None, None)), since_data(series, start))
        for plot, arrays in zip(self.plots, data, strict=True):
            if arrays is None:
                plot.visible = False
                continue
            # every rejected correction survives the decimation: they are what the plot is for
            keep = np.isfinite(arrays[-1]) if plot is self.innovation_plot else None
            plot.data = self._decimate(arrays, keep=keep)
            plot.visible = True


def lengths(series: dict[str, Any]) -> tuple[int, ...]:
    """The rows of each series: what the panel compares to skip a refresh when nothing was recorded."""
    return tuple(getattr(record, "appended", len(record)) for record in (series or {}).values())

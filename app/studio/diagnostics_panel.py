"""Diagnostics: the seed's status (name, level, message, values) and live plots over the replay time.

The status is `Session.diagnostics()` (`prism_loc.diagnostics`), the very source of evaluate's /diagnostics
in localization.mcap: this panel shows its values as they are, computing none. Whatever else the backend
reports is in the collapsed "All diagnostics" table; the plots come from the Session's update history (ESS and
particles only for a backend with particles) and from what the backend records over time (`state.series`:
innovations with their gate, IMU biases, time since each correction; `app/studio/series_plots.py`).

A/B: with a B loaded (`frame.b`), the error plot gives way to one with both sets' errors on a common time axis.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from app.studio.frame import Frame, errors_against_reference
from app.studio.panel import Panel
from app.studio.robot_layers import B_HEX
from app.studio.series_plots import SeriesPlots, lengths

LEVEL_COLORS = {"OK": "green", "WARN": "orange", "ERROR": "red"}
PLOT_PERIOD_S = 0.5  # plots resend their whole arrays: refresh at 2 Hz, not at the frame rate
PLOT_MAX_POINTS = 1500  # decimated evenly beyond this


def decimate(
    arrays: tuple[np.ndarray, ...], limit: int = PLOT_MAX_POINTS, keep: np.ndarray | None = None
) -> tuple[np.ndarray, ...]:
    """`limit` rows evenly spaced, plus every row where `keep` (n,) is True."""
    n = len(arrays[0])
    if n <= limit:
        return arrays
    rows = np.linspace(0, n - 1, limit).astype(np.int64)
    if keep is not None:
        rows = np.union1d(rows, np.flatnonzero(keep))
    return tuple(a[rows] for a in arrays)


def from_first_complete_row(arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...] | None:
    """(t, *series) from the first row where every series is finite; None when no row is.

    viser 1.1.1's uPlot draws nothing at all on a linear axis when a series starts with NaN (seen in chromium; NaN
    later on is a gap), as the errors do before the reference starts, or B's before B's first update.
    """
    complete = np.logical_and.reduce([np.isfinite(a) for a in arrays[1:]])
    if not np.any(complete):
        return None
    first = int(np.argmax(complete))
    return tuple(a[first:] for a in arrays)


def on_common_times(t_a: np.ndarray, series_a: tuple, t_b: np.ndarray, series_b: tuple) -> tuple[np.ndarray, ...]:
    """(t, *series_a, *series_b) on the union of both sets' update times: each series interpolated linearly
    between its own finite points, NaN outside their span (A and B update at their own stamps)."""
    t = np.union1d(t_a, t_b)
    out = [t]
    for times, series in ((t_a, series_a), (t_b, series_b)):
        for values in series:
            finite = np.isfinite(values)
            if np.count_nonzero(finite) < 2:
                out.append(np.full(len(t), np.nan))
                continue
            tf, vf = times[finite], values[finite]
            inside = (t >= tf[0]) & (t <= tf[-1])
            out.append(np.where(inside, np.interp(t, tf, vf), np.nan))
    return tuple(out)


def relocalization_rows(state) -> list[tuple[str, str]]:
    """(label, value) rows of a global relocalization: its state (searching, pending: waiting for motion, verifying
    k/n counted scans, committed, ambiguous), search time, scans and candidates (none when idle)."""
    if not state.relocalization:
        return []
    d = state.diagnostics or {}
    rows = [("relocalization", state.relocalization)]
    search_s = d.get("reloc_search_s")
    if search_s is not None and np.isfinite(search_s) and search_s > 0.0:
        rows.append(("search time (s)", f"{search_s:.3f}"))
    if d.get("reloc_scans_used") is not None:
        used, skipped = int(d["reloc_scans_used"]), int(d.get("reloc_scans_skipped", 0))
        rows.append(("scans used / skipped", f"{used} / {skipped}"))
    count = 0 if state.candidates is None else len(np.asarray(state.candidates).reshape(-1, 3))
    posteriors = np.asarray(state.candidate_posteriors if state.candidate_posteriors is not None else ()).reshape(-1)
    if count:  # how far verification has got: how many places are still in the running, and the best one's share
        rows.append(
            ("candidates", f"{count}, best p {posteriors.max():.2f}" if len(posteriors) == count else str(count))
        )
    return rows


def status_markdown(status: Any, state: Any = None) -> str:
    """The status as published: `name`, level and message, then its values in their order, as they are.

    Below them, only while a global relocalization runs, its search time (the backend's, not a status value).
    """
    if status is None:
        return "waiting for data"
    color = LEVEL_COLORS.get(status.level, "gray")
    lines = [
        f"<span style='color:{color}'>**{status.level}**</span> {status.message}",
        "",
        f"| {status.name} | |",
        "|---|---|",
        # "nan" is what the status carries before a value is measured (as ROS diagnostics do); a dash reads better
        *(f"| {key} | {'—' if value == 'nan' else value} |" for key, value in status.values.items()),
    ]
    if state is not None:
        lines.extend(f"| {label} | {value} |" for label, value in relocalization_rows(state) if "search" in label)
    return "\n".join(lines)


def other_diagnostics_markdown(diagnostics: dict) -> str:
    """Whatever else the backend reports (counters, recovery weights, ...), as a table."""
    rows = [
        f"| {key} | {float(value):.4g} |"
        for key, value in sorted(diagnostics.items())
        if isinstance(value, (int, float, np.floating, np.integer))
    ]
    return "\n".join(["| | |", "|---|---|", *rows]) if rows else "nothing else reported"


class DiagnosticsPanel(Panel):
    title = "Diagnostics"

    def __init__(self, studio) -> None:
        super().__init__(studio)
        import viser.uplot as up

        gui = self.gui
        empty = np.zeros(0)
        x_axis = up.Series(label="t (s)")
        seconds = {"x": up.Scale(time=False), "y": up.Scale(auto=True)}  # log seconds, not dates
        with gui.add_folder(self.title):
            self.values = gui.add_markdown("waiting for data")
            with gui.add_folder("All diagnostics", expand_by_default=False):
                self.others = gui.add_markdown("")
            self.error_plot = gui.add_uplot(
                (empty, empty, empty),
                (x_axis, up.Series(label="position error (m)", stroke="#1e5aff", width=2),
                 up.Series(label="yaw error (rad)", stroke="#ff9600", width=2)),
                title="error vs reference", height=150, visible=False, scales=seconds,
            )  # fmt: skip
            self.ab_error_plot = gui.add_uplot(
                (empty, empty, empty, empty, empty),
                (x_axis, up.Series(label="A position (m)", stroke="#1e5aff", width=2),
                 up.Series(label="A yaw (rad)", stroke="#ff9600", width=2),
                 up.Series(label="B position (m)", stroke=B_HEX, width=2),
                 up.Series(label="B yaw (rad)", stroke=B_HEX, width=2, dash=(6.0, 4.0))),
                title="error vs reference: A and B", height=170, visible=False, scales=seconds,
            )  # fmt: skip
            self.ess_plot = gui.add_uplot(
                (empty, empty, empty),
                (x_axis, up.Series(label="ESS", stroke="#00aa50", width=2),
                 up.Series(label="particles", stroke="#7a3cdc", width=2)),
                title="ESS and particle count", height=150, visible=False, scales=seconds,
            )  # fmt: skip
            self.time_plot = gui.add_uplot(
                (empty, empty), (x_axis, up.Series(label="update (ms)", stroke="#dc143c", width=2)),
                title="update time", height=130, visible=False, scales=seconds,
            )  # fmt: skip
            self.series_plots = SeriesPlots(gui, decimate)
        self._last_plot = 0.0
        self._plotted_len: tuple = ()

    def update(self, frame: Frame) -> None:
        self.values.content = status_markdown(getattr(frame, "diagnostic", None), frame.state)
        self.others.content = other_diagnostics_markdown(frame.state.diagnostics or {})
        now = time.monotonic()
        history = frame.history
        count = len(history["t"]) if history else 0
        b = getattr(frame, "b", None)
        b_count = len(b.history["t"]) if b is not None and b.history else -1  # -1: no B
        series = frame.state.series or {}
        reference = frame.reference_path
        # the reference's length and ends: a reference chosen in the page redraws the error plot while paused
        reference_key = (len(reference), *reference[[0, -1]].ravel().tolist()) if len(reference) else (0,)
        plotted = (count, b_count, lengths(series), reference_key)
        if now - self._last_plot < PLOT_PERIOD_S or plotted == self._plotted_len:
            return
        self._last_plot, self._plotted_len = now, plotted
        self.series_plots.update(series, frame.start)
        plots = (self.ess_plot, self.time_plot, self.error_plot, self.ab_error_plot)
        if count < 2:
            # viser 1.1.1's uPlot fixes its x range when it is mounted: mounted on fewer than two distinct times
            # (empty, or after a restart) it never draws what it is sent later (seen in chromium). So a plot is
            # hidden until it has two points, and shown (mounted afresh) with its data.
            for plot in plots:
                plot.visible = False
            return
        t = history["t"] - frame.start
        particles = bool(np.any(history["particle_count"] > 0))  # a backend without particles (fusion3d): no ESS plot
        if particles:
            self.ess_plot.data = decimate((t, history["ess"], history["particle_count"]))
        self.ess_plot.visible = particles
        self.time_plot.data = decimate((t, history["update_ms"]))
        self.time_plot.visible = True
        has_reference = len(frame.reference_path) >= 2
        both = has_reference and b_count >= 2
        error_data = ab_data = None
        if both:
            a_errors = errors_against_reference(history, frame.reference_path)
            b_errors = errors_against_reference(b.history, frame.reference_path)  # B runs on A's log: A's reference
            ab_data = from_first_complete_row(
                on_common_times(
                    t, (a_errors["position_error"], a_errors["yaw_error"]),
                    b.history["t"] - frame.start, (b_errors["position_error"], b_errors["yaw_error"]),
                )
            )  # fmt: skip
        elif has_reference:
            errors = errors_against_reference(history, frame.reference_path)
            error_data = from_first_complete_row((t, errors["position_error"], errors["yaw_error"]))
        show_ab, show_error = (data is not None and len(np.unique(data[0])) >= 2 for data in (ab_data, error_data))
        if show_ab:
            self.ab_error_plot.data = decimate(ab_data)
        if show_error:
            self.error_plot.data = decimate(error_data)
        if self.ab_error_plot.visible != show_ab:
            self.ab_error_plot.visible = show_ab
        self.error_plot.visible = show_error

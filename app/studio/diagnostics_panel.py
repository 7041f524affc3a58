"""Diagnostics: level + message, the estimator's numbers, and live plots over the replay time.

Values come from `EstimatorState.diagnostics` (whatever the backend reports, known keys first) and the
Session's update history; the app computes only display quantities (scan rate, seconds since, errors
against the reference for the plot).
"""

from __future__ import annotations

import collections
import time

import numpy as np

from app.studio.frame import Frame, errors_against_reference
from app.studio.panel import Panel

# Known diagnostics keys, in display order, with their label and format.
KNOWN = (
    ("ess", "effective sample size", "{:.0f}"),
    ("particle_count", "particles", "{:.0f}"),
    ("cov_trace_xy", "position cov trace (m²)", "{:.4f}"),
    ("yaw_var", "yaw variance (rad²)", "{:.5f}"),
    ("update_ms", "update time (ms)", "{:.2f}"),
)
LEVEL_COLORS = {"OK": "green", "WARN": "orange", "ERROR": "red"}
PLOT_PERIOD_S = 0.5  # plots resend their whole arrays: refresh at 2 Hz, not at the frame rate
PLOT_MAX_POINTS = 1500  # decimated evenly beyond this
SCAN_RATE_WINDOW_S = 2.0  # log seconds


def decimate(arrays: tuple[np.ndarray, ...], limit: int = PLOT_MAX_POINTS) -> tuple[np.ndarray, ...]:
    n = len(arrays[0])
    if n <= limit:
        return arrays
    keep = np.linspace(0, n - 1, limit).astype(np.int64)
    return tuple(a[keep] for a in arrays)


class ScanRate:
    """Scans per second of log time over the last few seconds, from the running scan counter."""

    def __init__(self) -> None:
        self._samples: collections.deque[tuple[float, float]] = collections.deque()

    def add(self, t: float, scans: float) -> float | None:
        if self._samples and t < self._samples[-1][0]:
            self._samples.clear()  # seek backwards
        self._samples.append((t, scans))
        while len(self._samples) > 2 and t - self._samples[0][0] > SCAN_RATE_WINDOW_S:
            self._samples.popleft()
        (t0, s0), (t1, s1) = self._samples[0], self._samples[-1]
        return (s1 - s0) / (t1 - t0) if t1 - t0 > 0.5 else None


def relocalization_rows(state) -> list[tuple[str, str]]:
    """(label, value) rows of a global relocalization: its state, search time and scans (none when idle)."""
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
    return rows


def diagnostics_markdown(frame: Frame, scan_rate: float | None) -> str:
    state = frame.state
    d = state.diagnostics or {}
    color = LEVEL_COLORS.get(state.level, "gray")
    lines = [f"<span style='color:{color}'>**{state.level}**</span> {state.message or ''}", "", "| | |", "|---|---|"]
    for key, label, fmt in KNOWN:
        if key in d and d[key] is not None and np.isfinite(d[key]):
            lines.append(f"| {label} | {fmt.format(d[key])} |")
    lines.append(f"| scan rate (Hz) | {'—' if scan_rate is None else f'{scan_rate:.1f}'} |")
    for key, label in (("last_scan_stamp", "s since last scan"), ("last_update_stamp", "s since last update")):
        stamp = d.get(key)
        value = "—" if stamp is None or not np.isfinite(stamp) else f"{frame.time - stamp:.2f}"
        lines.append(f"| {label} | {value} |")
    lines.extend(f"| {label} | {value} |" for label, value in relocalization_rows(state))
    return "\n".join(lines)


def other_diagnostics_markdown(diagnostics: dict) -> str:
    """Whatever else the backend reports (counters, recovery weights, ...), as a table."""
    shown = {k for k, _, _ in KNOWN} | {"last_scan_stamp", "last_update_stamp"}
    rows = [
        f"| {key} | {float(value):.4g} |"
        for key, value in sorted(diagnostics.items())
        if key not in shown and isinstance(value, (int, float, np.floating, np.integer))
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
        self._scan_rate = ScanRate()
        self._last_plot = 0.0
        self._plotted_len = -1

    def update(self, frame: Frame) -> None:
        scans = (frame.state.diagnostics or {}).get("scans_received")
        rate = None if scans is None else self._scan_rate.add(frame.time, float(scans))
        if rate is None and scans is not None and frame.time - frame.start > SCAN_RATE_WINDOW_S:
            rate = float(scans) / (frame.time - frame.start)  # just after a seek: the average since the start
        self.values.content = diagnostics_markdown(frame, rate)
        self.others.content = other_diagnostics_markdown(frame.state.diagnostics or {})
        now = time.monotonic()
        history = frame.history
        count = len(history["t"]) if history else 0
        if now - self._last_plot < PLOT_PERIOD_S or count == self._plotted_len:
            return
        self._last_plot, self._plotted_len = now, count
        plots = (self.ess_plot, self.time_plot, self.error_plot)
        if count < 2:
            # viser 1.1.1's uPlot fixes its x range when it is mounted: mounted on fewer than two distinct times
            # (empty, or after a restart) it never draws what it is sent later (seen in chromium). So a plot is
            # hidden until it has two points, and shown (mounted afresh) with its data.
            for plot in plots:
                plot.visible = False
            return
        t = history["t"] - frame.start
        self.ess_plot.data = decimate((t, history["ess"], history["particle_count"]))
        self.time_plot.data = decimate((t, history["update_ms"]))
        self.ess_plot.visible = self.time_plot.visible = True
        has_reference = len(frame.reference_path) >= 2
        if has_reference:
            errors = errors_against_reference(history, frame.reference_path)
            self.error_plot.data = decimate((t, errors["position_error"], errors["yaw_error"]))
        self.error_plot.visible = has_reference

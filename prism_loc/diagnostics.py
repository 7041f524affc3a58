"""The seed's diagnostic status for the MCL backends (laser2d, ndt3d), on the log's clock.

The seed's nodes publish `diagnostic_msgs/DiagnosticArray` once per second with one status,
`prism_loc: localization`; `diagnose` computes it from what the session knows (`SessionView`: map, sensor
stamps, zero-stamped drops) and what the estimator reports (`EstimatorState`, with the reader's skipped messages
already folded in by `Session.state()`), at a log time `now` (never wall time). Rules, worst level wins:

- ERROR: no map; no sensor topic, or no scan / cloud within the input timeout of the log's start; no pose seed
  (no particles and no global relocalization running) after `startup_timeout_s`; scans stopped: none for
  max(`input_timeout_s`, `input_timeout_periods` x the observed period).
- WARN: odometry or sensor TF lookups failing (the last scan was skipped for TF); relocalization pending,
  ambiguous or without candidate; effective particle count below `min_neff_fraction` x particles for
  `min_neff_updates` updates in a row; zero-stamped scans dropped by the replay; whatever the estimator itself
  reports as WARN (e.g. skipped messages).

Values (KeyValue strings): `VALUE_KEYS`. The studio's diagnostics panel, its timeline strip and evaluate's
/diagnostics in localization.mcap all read `Session.diagnostics(now)` / `Session.diagnostic_timeline()`.

fusion3d has its own status (`FUSION_STATUS_NAME`, `diagnose_fusion`): ERROR with no IMU or no initialisation after
`startup_timeout_s`, or the IMU stopped; WARN with no accepted correction (NDT with a map, else GNSS) for
`correction_timeout_s` (the covariance grows), IMU gaps, and the estimator's own warnings; `status_name(backend)`
names it already, and `diagnose` is where a `diagnose_fusion` would be dispatched from.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.errors import UserError
from prism_loc.params import from_mapping, param
from prism_loc.yaml_safe import load_yaml_file

STATUS_NAME = "prism_loc: localization"  # laser2d, ndt3d
FUSION_STATUS_NAME = "prism_loc_fusion: fusion"  # fusion3d: its own rules (diagnose_fusion)
# the seed's values of the fusion status, in its order (the estimator's diagnostics carry them)
FUSION_VALUE_KEYS = (
    "imu_rate_hz",
    "imu_gaps_total",
    "seconds_since_ndt_correction",
    "seconds_since_gnss_correction",
    "ndt_rejected_total",
    "gnss_rejected_total",
    "covariance_trace_position",
    "tf_child_frame",
    "map_to_base_fallback_active",
    "yaw_source",
)
LEVELS = ("OK", "WARN", "ERROR")  # rising severity
VALUE_KEYS = (
    "n_eff",
    "particles",
    "covariance_trace_xy",
    "covariance_yaw",
    "input_rate_hz",
    "seconds_since_last_input",
    "seconds_since_last_update",
    "relocalization",
    "relocalization_scans_used",
    "relocalization_scans_skipped",
)
PERIOD_S = 1.0  # s of log time between two statuses (the seed publishes at 1 Hz)
RATE_WINDOW_S = 2.0  # s of log time over which input_rate_hz counts messages
MAX_NEFF_UPDATES = 100  # most recent updates' n_eff fractions a SessionView carries
PERIOD_SAMPLES = 20  # most recent inter-message intervals whose median is "the observed period"
PENDING = ("searching", "pending", "verifying")  # relocalization states that have not committed yet


@dataclass(frozen=True)
class DiagnosticsParams:
    """Thresholds of the seed's level rules (the `diagnostics:` section of a parameter file)."""

    startup_timeout_s: float = param(
        30.0, doc="ERROR when no pose seed has been given this long after the log's start", group="diagnostics",
        unit="s", low=1.0, high=3600.0, step=1.0,
    )  # fmt: skip
    input_timeout_s: float = param(
        1.0, doc="ERROR when no scan / cloud came for this long (or input_timeout_periods periods, the longer)",
        group="diagnostics", unit="s", low=0.05, high=600.0, step=0.05,
    )  # fmt: skip
    input_timeout_periods: float = param(
        5.0, doc="ERROR when no scan / cloud came for this many observed periods (or input_timeout_s, the longer)",
        group="diagnostics", unit="periods", low=1.0, high=1000.0, step=0.5,
    )  # fmt: skip
    correction_timeout_s: float = param(
        5.0, doc="fusion3d: WARN when no NDT (with a map) or GNSS correction was accepted for this long",
        group="diagnostics", unit="s", low=0.1, high=3600.0, step=0.1,
    )  # fmt: skip
    # 0.005: right after a sharp measurement (laser2d's product of 240 tempered beam likelihoods) a well-localised
    # filter's n_eff is often 1-5 % of its particles while it tracks to 1-2 cm, and a warning on good updates teaches
    # the user to ignore it; 0.5 % is ~10 of 2000: a handful of particles carry the estimate, the depletion this is for.
    min_neff_fraction: float = param(
        0.005, doc="WARN when the effective particle count stays below this fraction of the particles (see next)",
        group="diagnostics", unit="", low=0.0, high=1.0, step=0.01,
    )  # fmt: skip
    # 3: one update can be that sharp on a healthy filter (the bundled sample: n_eff 5 of 2000 once at 27.8 s, 98 and
    # 25 at the updates around it; the first scan after a 4 s gap: 1 of 501, then 61 two updates on); depletion is
    # the filter staying there, which a WARN on a single update would bury under false alarms.
    min_neff_updates: int = param(
        3, doc="WARN only when n_eff stays under min_neff_fraction this many updates in a row (one sharp one is not)",
        group="diagnostics", unit="updates", low=1, high=MAX_NEFF_UPDATES, step=1,
    )  # fmt: skip


def load_diagnostics_params(path: str | Path) -> DiagnosticsParams:
    """The `diagnostics:` section of a YAML file (every other key ignored); defaults without one.

    Note: `prism_loc.params.load_yaml` rejects unknown top-level keys, so our backend parameter files cannot
    carry this section yet; a separate file (or that loader learning the key) is needed.
    """
    document = load_yaml_file(Path(path), "parameter file") or {}
    if not isinstance(document, dict):
        raise UserError(f"{path}: expected a mapping at the top level")
    return from_mapping(DiagnosticsParams, document.get("diagnostics") or {}, source=f"{path}: diagnostics")


@dataclass(frozen=True)
class DiagnosticStatus:
    """One diagnostic_msgs/DiagnosticStatus: `level` "OK" / "WARN" / "ERROR", `values` as KeyValue strings."""

    name: str
    level: str
    message: str
    values: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SessionView:
    """What the session knows that the estimator does not, on the log's clock (s)."""

    start: float  # the log's first stamp
    has_map: bool  # the backend has what it needs of a map (fusion3d also runs without one)
    input_topic: str | None  # the scan / cloud topic; None: the log has none
    input_kind: str = "scan"  # "scan" or "cloud", for the messages
    input_stamps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (K,) header stamps so far, sorted
    last_update_stamp: float | None = None  # the last filter update's stamp
    zero_stamps_dropped: int = 0  # input messages with stamp 0 the replay dropped (since its last restart / seek)
    map_given: bool = False  # a map was given (fusion3d: NDT corrections expected)
    # (K,) n_eff / particles of the last K <= MAX_NEFF_UPDATES filter updates, oldest first; empty: only the state's
    recent_neff_fractions: np.ndarray = field(default_factory=lambda: np.zeros(0))


def status_name(backend: str) -> str:
    return FUSION_STATUS_NAME if backend == "fusion3d" else STATUS_NAME


def observed_period(stamps: np.ndarray) -> float | None:
    """s: median of the last PERIOD_SAMPLES intervals (a gap does not stretch it); None before two messages."""
    intervals = np.diff(stamps[-(PERIOD_SAMPLES + 1) :])
    intervals = intervals[intervals > 0.0]
    return float(np.median(intervals)) if len(intervals) else None


def input_timeout(params: DiagnosticsParams, stamps: np.ndarray) -> float:
    period = observed_period(stamps)
    return max(params.input_timeout_s, params.input_timeout_periods * period if period else 0.0)


def diagnose_fusion(
    view: SessionView, state: EstimatorState, now: float, params: DiagnosticsParams | None = None
) -> DiagnosticStatus:
    """fusion3d's status at log time `now` (s): its IMU and correction rules (module docstring) and its values."""
    params = params or DiagnosticsParams()
    d = state.diagnostics or {}
    since_start = now - view.start
    problems: list[tuple[str, str]] = []
    imu_samples = float(d.get("imu_samples", 0.0))
    last_imu = state.stamp  # the filter's clock is its last IMU sample
    if imu_samples == 0:
        if since_start > params.startup_timeout_s:
            problems.append(("ERROR", f"no IMU after {params.startup_timeout_s:g} s (startup_timeout_s)"))
    elif last_imu is not None and now - last_imu > params.input_timeout_s:
        problems.append(
            ("ERROR", f"IMU stopped: none for {now - last_imu:.1f} s (timeout {params.input_timeout_s:g} s)")
        )
    if not state.initialized and since_start > params.startup_timeout_s:
        problems.append(("ERROR", f"not initialised after {params.startup_timeout_s:g} s (startup_timeout_s)"))
    if state.initialized:
        source, since = (
            ("NDT", "seconds_since_ndt_correction") if view.map_given else ("GNSS", "seconds_since_gnss_correction")
        )
        age = float(d.get(since, math.nan))
        if math.isfinite(age) and age > params.correction_timeout_s:
            problems.append(("WARN", f"no accepted {source} correction for {age:.1f} s: the covariance grows"))
    gaps = int(d.get("imu_gaps_total", 0))
    if gaps:
        problems.append(("WARN", f"{gaps} IMU gap{'s' if gaps != 1 else ''}"))
    level, message = _compose(problems, state.level, state.message)
    values = {key: _value_text(d.get(key)) for key in FUSION_VALUE_KEYS}
    return DiagnosticStatus(FUSION_STATUS_NAME, level, message, values)


def _value_text(value) -> str:
    """A fusion value as ROS diagnostics carry it: strings as they are, counts as integers, the rest as numbers."""
    if isinstance(value, str):
        return value
    if value is None or not math.isfinite(float(value)):
        return "nan"
    number = float(value)
    return str(int(number)) if number.is_integer() else _number(number, 6 if abs(number) < 1 else 3)


def diagnose(
    view: SessionView, state: EstimatorState, now: float, params: DiagnosticsParams | None = None, name: str = ""
) -> DiagnosticStatus:
    """The status at log time `now` (s); see the module docstring for the rules."""
    if name == FUSION_STATUS_NAME:
        return diagnose_fusion(view, state, now, params)
    params = params or DiagnosticsParams()
    d = state.diagnostics or {}
    stamps = np.asarray(view.input_stamps, dtype=float)
    stamps = stamps[stamps <= now]
    kind = view.input_kind
    since_start = now - view.start
    problems: list[tuple[str, str]] = []
    if not view.has_map:
        problems.append(("ERROR", "no map"))
    timeout = input_timeout(params, stamps)
    if view.input_topic is None:
        problems.append(("ERROR", f"no {kind} topic"))
    elif len(stamps) == 0:
        if since_start > timeout:
            problems.append(("ERROR", f"no {kind} received on {view.input_topic} in {since_start:.1f} s"))
    elif now - stamps[-1] > timeout:
        problems.append(("ERROR", f"{kind}s stopped: none for {now - stamps[-1]:.1f} s (timeout {timeout:.1f} s)"))
    reloc = state.relocalization
    if not state.initialized and reloc is None and since_start > params.startup_timeout_s:
        problems.append(("ERROR", f"no pose seed after {params.startup_timeout_s:g} s (startup_timeout_s)"))
    tf_failure = float(d.get("last_tf_failure_stamp", math.nan))
    if len(stamps) and tf_failure >= stamps[-1]:
        count = int(d.get("tf_failures", 0))
        problems.append(("WARN", f"TF lookup failing ({count} {kind}{'s' if count != 1 else ''} skipped)"))
    if reloc is not None and reloc != "committed":
        candidates = state.candidates
        if reloc == "ambiguous":
            problems.append(("WARN", "relocalization ambiguous"))
        elif reloc.startswith(PENDING):
            problems.append(("WARN", f"relocalization {reloc}"))
        if (candidates is None or len(candidates) == 0) and d.get("reloc_scans_used", 0) > 0:
            problems.append(("WARN", "relocalization without candidate"))  # a search ran and found none
    n_eff, particles = _n_eff(state), _particles(state)
    if state.initialized and view.last_update_stamp is not None and particles and math.isfinite(n_eff):
        fractions = np.asarray(view.recent_neff_fractions, dtype=float)
        if len(fractions) == 0:
            fractions = np.array([n_eff / particles] * params.min_neff_updates)
        run = params.min_neff_updates
        if len(fractions) >= run and np.all(fractions[-run:] < params.min_neff_fraction):
            problems.append(("WARN", f"n_eff {n_eff:.0f} below {params.min_neff_fraction:g} x {particles} particles"
                                     f" for {run} update{'s' if run != 1 else ''}"))  # fmt: skip
    if view.zero_stamps_dropped:
        count = view.zero_stamps_dropped
        problems.append(("WARN", f"{count} zero-stamped {kind}{'s' if count != 1 else ''} dropped"))
    level, message = _compose(problems, state.level, state.message)
    values = _values(view, state, now, stamps, n_eff, particles)
    return DiagnosticStatus(name or STATUS_NAME, level, message, values)


def _compose(problems: list[tuple[str, str]], own_level: str, own_message: str) -> tuple[str, str]:
    """Worst level first; a rule's text is replaced by the estimator's more detailed part that starts with it."""
    own = [part for part in (own_message or "").split("; ") if part]
    if own_level not in LEVELS:
        own_level = "WARN"
    texts = []
    for level, text in problems:
        detail = next((part for part in own if part.startswith(text)), None)
        if detail is not None:
            own.remove(detail)
        texts.append((level, detail or text))
    if own_level != "OK" or not texts:  # the estimator's OK message ("tracking") only when no rule fired
        texts.extend((own_level, part) for part in own)
    if not texts:
        return own_level, ""
    texts.sort(key=lambda item: -LEVELS.index(item[0]))  # stable: rule order within a level
    worst = texts[0][0] if problems or own_level != "OK" else "OK"
    return worst, "; ".join(text for _, text in texts)


def _n_eff(state: EstimatorState) -> float:
    d = state.diagnostics or {}
    return float(d.get("n_eff", d.get("ess", math.nan)))


def _particles(state: EstimatorState) -> int:
    if state.particles is not None:
        return len(state.particles)
    d = state.diagnostics or {}
    return int(d.get("particles", d.get("particle_count", 0)))


def _number(value: float, digits: int) -> str:
    return "nan" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _values(
    view: SessionView, state: EstimatorState, now: float, stamps: np.ndarray, n_eff: float, particles: int
) -> dict[str, str]:
    d, cov = state.diagnostics or {}, state.covariance
    recent = stamps[stamps >= now - RATE_WINDOW_S]
    span = recent[-1] - recent[0] if len(recent) >= 2 else 0.0
    rate = (len(recent) - 1) / span if span > 0.0 else (0.0 if len(stamps) and not len(recent) else math.nan)
    last_input = now - stamps[-1] if len(stamps) else math.nan
    last_update = math.nan if view.last_update_stamp is None else now - view.last_update_stamp
    return {
        "n_eff": _number(n_eff, 1),
        "particles": str(particles),
        "covariance_trace_xy": _number(math.nan if cov is None else float(cov[0, 0] + cov[1, 1]), 6),
        "covariance_yaw": _number(math.nan if cov is None else float(cov[2, 2]), 6),  # variance, rad^2
        "input_rate_hz": _number(rate, 2),
        "seconds_since_last_input": _number(max(last_input, 0.0), 3),
        "seconds_since_last_update": _number(max(last_update, 0.0), 3),
        "relocalization": state.relocalization or "inactive",
        "relocalization_scans_used": str(int(d.get("reloc_scans_used", 0))),
        "relocalization_scans_skipped": str(int(d.get("reloc_scans_skipped", 0))),
    }


# Diagnostic ticks computed for one gap between consecutive stamps (a tick costs 1-6 ms): periodic work is bounded
# by the messages, not by the clock's span. A silent gap's status settles once its input timeouts pass (seconds),
# so the first ticks of a gap and its last one are computed and the middle of a longer gap is left out (grey on
# the replay bar). Stamps far ahead of their log time are skipped by the reader already (`check_stamp_lead`).
MAX_GAP_TICKS = 120


def bounded_gap(ticks: range) -> Iterable[int]:
    """The ticks of one gap to compute: all of a short gap; the first MAX_GAP_TICKS - 1 and the last of a long one."""
    return ticks if len(ticks) <= MAX_GAP_TICKS else chain(ticks[: MAX_GAP_TICKS - 1], ticks[-1:])


def tick_times(start: float, cursor: float, stamp: float, period: float = PERIOD_S) -> range:
    """Indices k of the ticks start + k * period in (cursor, stamp] (k >= 0)."""
    first = 0 if not math.isfinite(cursor) else max(math.floor((cursor - start) / period) + 1, 0)
    last = math.floor((stamp - start) / period)
    return range(first, last + 1)


class DiagnosticTimeline:
    """The status at each tick start + k s the replay has passed, kept across seeks (same log, same result).

    `record` overwrites a tick replayed again; `events_changed` drops the ticks from an inserted event on, which
    were computed without it.
    """

    def __init__(self, start: float, period: float = PERIOD_S) -> None:
        self.start, self.period = float(start), float(period)
        self.ticks: dict[int, DiagnosticStatus] = {}
        self._events: list[Any] = []

    def time_of(self, k: int) -> float:
        return self.start + k * self.period

    def events_changed(self, events: list[Any]) -> None:
        if len(events) == len(self._events) and all(a is b for a, b in zip(events, self._events, strict=True)):
            return  # by identity: an event's payload holds arrays
        same = next((i for i, (a, b) in enumerate(zip(events, self._events, strict=False)) if a is not b), None)
        same = min(len(events), len(self._events)) if same is None else same
        changed = [e.stamp for e in (*events[same:], *self._events[same:])]
        cut = min(changed) if changed else math.inf
        self.ticks = {k: s for k, s in self.ticks.items() if self.time_of(k) < cut}
        self._events = list(events)

    def record(self, k: int, status: DiagnosticStatus) -> None:
        self.ticks[k] = status

    def levels(self) -> list[tuple[float, str]]:
        """(tick time s, level) in time order."""
        return [(self.time_of(k), self.ticks[k].level) for k in sorted(self.ticks)]


def segments(levels: list[tuple[float, str]], period: float = PERIOD_S) -> list[tuple[float, float, str]]:
    """Runs of equal non-OK level over consecutive ticks: (first tick s, last tick s, level)."""
    runs: list[tuple[float, float, str]] = []
    for t, level in levels:
        if level == "OK":
            continue
        if runs and runs[-1][2] == level and t - runs[-1][1] <= period * 1.5:
            runs[-1] = (runs[-1][0], t, level)
        else:
            runs.append((t, t, level))
    return runs

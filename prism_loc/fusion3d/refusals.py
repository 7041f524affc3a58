"""Whether the filter refuses most of what it measures: the recent share of refused corrections per source.

Bar-Shalom, Li, Kirubarajan 2001 (sec. 5.4.2) size the gate so that a consistent filter refuses 1 - P_G of its
measurements (0.1 % at gate_probability 0.999). A filter that refuses most of them is not consistent: its covariance
is smaller than its error, and the lock-out guard only lets one through in `gate_lockout_rejections`. Such a filter
must not report tracking (the issue's start in motion refused 73 % of good RTK fixes with a 0.001 m^2 position
covariance). Refused here: rejected by the gate or, for NDT, a registration that did not converge or scored low
(a failing registration is no correction); fused: accepted, or forced by the lock-out guard.

The same window keeps each gated correction's normalised innovation squared (NIS, d^2 = r^T S^-1 r, the gate's
number): under the filter's model its mean is the source's degrees of freedom (3 for a fix, 6 for a registration;
Bar-Shalom et al. 2001 sec. 5.4.2), so `nis_per_dof_<source>` (mean d^2 / dof) near 1 says the source's trust is
consistent, well above 1 overconfident, well below cautious. Registrations refused before the gate have no d^2.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

MIN_CORRECTIONS = 3  # fewer in the window: too few to call a majority (an outage is correction_timeout's to report)
SOURCES = ("gnss", "ndt")


@dataclass
class RefusalWindow:
    """(stamp, refused, d^2 / dof or NaN) of each source's corrections over the last `window` s of their stamps."""

    window: float = 5.0  # s
    recent: dict[str, deque] = field(default_factory=lambda: {source: deque() for source in SOURCES})

    def add(self, source: str, stamp: float, refused: bool, nis_per_dof: float = math.nan) -> None:
        rows = self.recent[source]
        rows.append((float(stamp), bool(refused), float(nis_per_dof)))
        while rows and rows[0][0] <= stamp - self.window:
            rows.popleft()

    def fractions(self, now: float | None) -> dict[str, tuple[int, int]]:
        """source -> (refused, total) over the `window` s up to `now`, (now - window, now] (the filter's time; None: all kept)."""
        out = {}
        for source, rows in self.recent.items():
            kept = [refused for stamp, refused, _ in rows if now is None or stamp > now - self.window]
            out[source] = (sum(kept), len(kept))
        return out

    def warning(self, now: float | None) -> str:
        """The WARN message when a source refused more than half of at least MIN_CORRECTIONS recent corrections;
        "" otherwise."""
        parts = [
            f"{refused} of {total} {'GNSS fixes' if source == 'gnss' else 'NDT registrations'}"
            for source, (refused, total) in self.fractions(now).items()
            if total >= MIN_CORRECTIONS and 2 * refused > total
        ]
        if not parts:
            return ""
        return (
            f"inconsistent: refused {' and '.join(parts)} in the last {self.window:g} s (refusal_window); "
            "the covariance is smaller than the error"
        )

    def values(self, now: float | None) -> dict[str, float]:
        """Diagnostics: the refused share per source over the window (0 without corrections) and the mean d^2 / dof
        of its gated corrections (NaN without any)."""
        out = {
            f"refused_share_{source}": (refused / total if total else 0.0)
            for source, (refused, total) in self.fractions(now).items()
        }
        for source, rows in self.recent.items():
            nis = [v for stamp, _, v in rows if (now is None or stamp > now - self.window) and not math.isnan(v)]
            out[f"nis_per_dof_{source}"] = sum(nis) / len(nis) if nis else math.nan
        return out

"""The Mahalanobis (chi-square) gate of a Kalman update: a residual too unlikely under its innovation covariance is
refused before it reaches the filter (Bar-Shalom, Li, Kirubarajan 2001, sec. 5.4.2 "validation region").

Under the filter's model the squared Mahalanobis distance d^2 = r^T S^-1 r of an m-dimensional innovation r with
covariance S = H P H^T + R (Solà 2017 eq. 274's denominator) is chi-square with m degrees of freedom, so the gate
accepts when d^2 <= chi2.ppf(probability, m): with probability = 0.999 a consistent measurement is refused once in
a thousand.

`LockoutGuard`: a filter that drifted (or was started wrong) sees every later fix as an outlier and would refuse
them all; after `limit` consecutive rejections of one source, its next measurement is to be fused ungated (the
caller widens the covariance first), as robot_localization's rejection thresholds cannot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.stats import chi2


@dataclass(frozen=True)
class GateResult:
    accepted: bool
    mahalanobis_squared: float  # r^T S^-1 r
    threshold: float  # chi2.ppf(probability, dof); inf when the gate is open (probability 1)
    dof: int


@lru_cache(maxsize=64)
def chi_square_threshold(dof: int, probability: float) -> float:
    """The `probability` quantile of chi-square with `dof` degrees of freedom; inf for probability >= 1 (no gate)."""
    if dof < 1:
        raise ValueError(f"dof {dof}: expected at least 1")
    if not 0.0 < probability <= 1.0:
        raise ValueError(f"probability {probability}: expected in (0, 1]")
    if probability >= 1.0:
        return float("inf")
    return float(chi2.ppf(probability, dof))


def mahalanobis_squared(residual: np.ndarray, innovation_covariance: np.ndarray) -> float:
    """r^T S^-1 r through a Cholesky solve (S symmetric positive definite)."""
    r = np.asarray(residual, dtype=float).reshape(-1)
    chol = np.linalg.cholesky(np.asarray(innovation_covariance, dtype=float))
    z = np.linalg.solve(chol, r)
    return float(z @ z)


def gate(residual: np.ndarray, innovation_covariance: np.ndarray, probability: float = 0.999) -> GateResult:
    """Accept the residual (m,) when its squared Mahalanobis distance under S (m, m) is within the chi-square
    `probability` quantile for m degrees of freedom."""
    r = np.asarray(residual, dtype=float).reshape(-1)
    d2 = mahalanobis_squared(r, innovation_covariance)
    threshold = chi_square_threshold(len(r), float(probability))
    return GateResult(accepted=bool(d2 <= threshold), mahalanobis_squared=d2, threshold=threshold, dof=len(r))


@dataclass
class LockoutGuard:
    """Consecutive gate rejections per source ("gnss", "ndt") and how often each was let through ungated."""

    consecutive: dict[str, int] = field(default_factory=dict)
    forced: dict[str, int] = field(default_factory=dict)

    def due(self, source: str, limit: int) -> bool:
        """True when `source` was rejected `limit` times in a row: fuse its next measurement ungated."""
        return self.consecutive.get(source, 0) >= limit

    def record(self, source: str, accepted: bool, forced: bool = False) -> None:
        self.consecutive[source] = 0 if accepted else self.consecutive.get(source, 0) + 1
        if forced:
            self.forced[source] = self.forced.get(source, 0) + 1

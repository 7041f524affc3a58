"""The consistency bands of tests/matrix3d_consistency.py on series whose distribution is known: a mean of
correlated chi-square samples falls in the band of its effective samples 95 % of the time, and the white band,
counting every sample, holds it far less often."""

import numpy as np
import pytest
from matrix3d_consistency import autocorrelation_time, effective_samples, mean_band

DOF, LENGTH, RUNS = 6, 170, 2000  # a world's registrations: 170 of 6 dof


def _chi_square_series(rng: np.random.Generator, rho: float) -> np.ndarray:
    """(RUNS, LENGTH) d^2 of DOF-dimensional unit normals that are AR(1) in time with coefficient `rho`: each d^2
    is chi-square(DOF), its autocorrelation at lag k is rho^2k, so tau = (1 + rho^2) / (1 - rho^2)."""
    z = np.empty((RUNS, LENGTH, DOF))
    z[:, 0] = rng.standard_normal((RUNS, DOF))
    shocks = np.sqrt(1.0 - rho**2) * rng.standard_normal((RUNS, LENGTH, DOF))
    for t in range(1, LENGTH):
        z[:, t] = rho * z[:, t - 1] + shocks[:, t]
    return np.einsum("rtd,rtd->rt", z, z)


def _coverage(series: np.ndarray, samples: np.ndarray) -> float:
    low, high = mean_band(samples, DOF)
    means = series.mean(axis=1)
    return float(np.mean((low <= means) & (means <= high)))


@pytest.mark.parametrize(("rho", "white_coverage"), [(0.0, (0.93, 0.97)), (0.7, (0.55, 0.80))])
def test_the_effective_band_holds_95_percent_of_correlated_means(rho, white_coverage):
    series = _chi_square_series(np.random.default_rng(17), rho)
    tau = np.array([autocorrelation_time(s) for s in series])
    expected = (1.0 + rho**2) / (1.0 - rho**2)
    assert np.median(tau) == pytest.approx(expected, rel=0.15), np.median(tau)
    coverage = _coverage(series, np.array([effective_samples(s) for s in series]))
    assert 0.92 <= coverage <= 0.97, coverage
    white = _coverage(series, np.full(RUNS, float(LENGTH)))
    assert white_coverage[0] <= white <= white_coverage[1], white


def test_autocorrelation_time_of_a_constant_and_an_alternating_series_is_one():
    assert autocorrelation_time(np.full(50, 3.0)) == 1.0
    assert autocorrelation_time(np.tile([1.0, 5.0], 40)) == 1.0  # anti-correlated: kept >= 1, never narrower
    assert effective_samples(np.tile([1.0, 5.0], 40)) == 80.0

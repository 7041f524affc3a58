"""fusion3d GNSS: NavSatFix -> ENU against pymap3d, covariance handling, refusals, and the chi-square gate on fixes."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from prism_loc.fusion3d.eskf import STANDARD_GRAVITY, Eskf, ImuNoise, NominalState
from prism_loc.fusion3d.gate import chi_square_threshold, gate
from prism_loc.fusion3d.gnss import Datum, convert_fix
from prism_loc.fusion3d.measurements import point_measurement
from prism_loc.messages import NavSatFix

DATUM = Datum(48.137154, 11.576124, 519.0)  # Munich, Marienplatz


def _fix(lat, lon, alt, status=2, cov=None, cov_type=2, stamp=1.0):
    cov = np.diag([0.02**2, 0.02**2, 0.05**2]) if cov is None else cov
    return NavSatFix(stamp, "gnss", lat, lon, alt, status, 1, np.asarray(cov, dtype=float), cov_type)


@pytest.mark.parametrize("enu", [(0.0, 0.0, 0.0), (1234.5, -987.6, 12.3), (-25000.0, 40000.0, -300.0)])
def test_round_trip_through_pymap3d(enu):
    lat, lon, alt = pymap3d.enu2geodetic(*enu, DATUM.latitude, DATUM.longitude, DATUM.altitude)
    out = convert_fix(_fix(lat, lon, alt), DATUM)
    assert out.fix is not None and out.refusal == ""
    # 1e-6 m: the ECEF round trip in double precision at 50 km (float64 ulp of 6.4e6 m is ~1e-9 m).
    assert np.allclose(out.fix.position, enu, atol=1e-6)
    assert out.fix.covariance_from_message and np.allclose(np.diag(out.fix.covariance), [4e-4, 4e-4, 2.5e-3])


def test_unknown_covariance_takes_the_fallback_and_low_status_and_nan_are_refused():
    out = convert_fix(_fix(48.1372, 11.5762, 519.0, cov=np.zeros((3, 3)), cov_type=0), DATUM, 0, 1.5, 3.0)
    assert not out.fix.covariance_from_message
    assert np.array_equal(out.fix.covariance, np.diag([2.25, 2.25, 9.0]))
    low = convert_fix(_fix(48.1372, 11.5762, 519.0, status=0), DATUM, min_status=2)
    assert low.fix is None and "status 0 (fix) below the minimum 2 (GBAS (RTK) fix)" in low.refusal
    nan = convert_fix(_fix(float("nan"), 11.5762, 519.0), DATUM)
    assert nan.fix is None and "latitude, longitude, altitude" in nan.refusal
    zero = convert_fix(_fix(48.1372, 11.5762, 519.0, cov=np.zeros((3, 3)), cov_type=2), DATUM)
    assert zero.fix is None and "position_covariance" in zero.refusal and "positive definite" in zero.refusal
    no_fix = convert_fix(_fix(48.1372, 11.5762, 519.0, status=-1), DATUM, min_status=0)
    assert no_fix.fix is None and "no fix" in no_fix.refusal


def test_gate_threshold_is_the_chi_square_quantile():
    # chi2.ppf(0.999, 3) = 16.266 (tables); ppf(0.95, 1) = 3.841 = 1.96^2.
    assert chi_square_threshold(3, 0.999) == pytest.approx(16.2662, abs=1e-4)
    assert chi_square_threshold(1, 0.95) == pytest.approx(1.959964**2, abs=1e-5)
    assert chi_square_threshold(3, 1.0) == float("inf")
    s = np.diag([0.01, 0.01, 0.04])
    assert gate(np.array([0.3, 0.0, 0.0]), s).accepted  # d^2 = 9 < 16.27
    rejected = gate(np.array([0.3, 0.3, 0.0]), s)  # d^2 = 18
    assert not rejected.accepted and rejected.mahalanobis_squared == pytest.approx(18.0)


def test_a_3_m_gnss_jump_is_rejected_and_counted_while_normal_fixes_pass():
    """A still vehicle, zero-noise IMU at 100 Hz, fixes at 10 Hz with 5 cm noise; fix 100 jumps 3 m east."""
    rng = np.random.default_rng(7)
    sigma = 0.05  # m
    truth = np.array([20.0, -5.0, 1.0])
    filt = Eskf(
        NominalState(p=truth + np.array([0.3, -0.2, 0.1])),
        np.diag([1.0] * 3 + [0.1] * 3 + [1e-4] * 3 + [1e-4] * 3 + [1e-6] * 3),
        ImuNoise(0.02, 0.002, 0.0005, 0.00005),
    )
    lever = np.array([0.0, 0.0, 1.0])
    rejected_at = []
    for k in range(200):
        for _ in range(10):
            filt.propagate(np.array([0.0, 0.0, STANDARD_GRAVITY]), np.zeros(3), 0.01)
        measured = truth + lever + rng.normal(0.0, sigma, 3)
        if k == 100:
            measured = measured + np.array([3.0, 0.0, 0.0])
        m = point_measurement(filt.x, lever, measured, np.eye(3) * sigma**2)
        outcome = filt.update(m.residual, m.jacobian, m.noise, gate_probability=0.999)
        if not outcome.accepted:
            rejected_at.append(k)
            assert outcome.gate.mahalanobis_squared > 100 * outcome.gate.threshold  # 3 m at ~5 cm: d^2 ~ 3000
    assert rejected_at == [100]
    assert (filt.rejected, filt.accepted) == (1, 199)
    # The estimate was not pulled by the jump: it stays within a few sigma / sqrt(n) of the truth.
    assert np.linalg.norm(filt.x.p - truth) < 0.05


def test_an_asymmetric_covariance_is_refused_within_allclose_tolerance() -> None:
    # the symmetry check is np.allclose(C, C.T, rtol=1e-9, atol=1e-12) written out: an off-diagonal pair differing
    # by 1e-13 m^2 (under atol) or by 1e-10 of itself (under rtol) passes, one differing by 1e-3 m^2 is refused.
    base = np.array([[0.04, 0.01, 0.0], [0.01, 0.04, 0.0], [0.0, 0.0, 0.09]])
    for delta, usable in ((1e-13, True), (0.01 * 1e-10, True), (1e-3, False)):
        cov = base.copy()
        cov[0, 1] += delta
        out = convert_fix(_fix(48.1372, 11.5762, 519.0, cov=cov), DATUM)
        assert (out.fix is not None) == usable, delta
        assert usable or "expected a symmetric matrix" in out.refusal

"""Consistency of a fusion3d replay against the simulator's truth: NIS of each source, NEES of base_link's pose.

Bar-Shalom, Li, Kirubarajan 2001 sec. 5.4.2: under a consistent filter the normalised innovation squared of an
m-dimensional correction, d^2 = r^T S^-1 r, is chi-square with m degrees of freedom, white in time, so the mean of
N of them lies in chi2.ppf([0.025, 0.975], N m) / N 95 % of the time; the normalised estimation error squared of
the pose, e^T P^-1 e over 6 dof, likewise. NIS comes from the filter's own record (`state().series`, the gate's
d^2 of every gated correction); NEES from the pose and covariance of every filter update against the truth.

A mean of correlated samples varies more than one of white ones: N samples are N / tau independent ones, tau the
integrated autocorrelation time, var(mean) = tau var(x) / N. NEES of successive updates is correlated (one error
persists between two fixes, through an outage); registrations share map voxels and scene from scan to scan; the
fixes share the filter's state. So every source's band is the chi-square band of its effective samples N / tau,
estimated the same way for NIS and NEES from the series itself (`effective_samples`) with Geyer's initial monotone
sequence estimator (Geyer 1992, "Practical Markov chain Monte Carlo", Stat. Sci. 7, sec. 3.3; the one Stan uses):
tau = -1 + 2 sum_m Gamma_m / gamma_0 over the sums of adjacent autocovariances Gamma_m = gamma_2m + gamma_2m+1,
stopped before the first one not positive and made non-increasing. Why this one: it needs no tuning constant and
uses every lag the series supports, where batch means, with 46-170 samples per world, has 6-13 batches of
sqrt(N) and so a tau uncertain by +-40-60 % (measured: the GNSS series' batch-means tau 0.24-1.9 where the
initial sequence gives 1.0-1.9); and pairing lags is less noisy than stopping at the first non-positive single
lag (the former estimator, Sokal 1997 eq. 2.21). tau is kept >= 1: a consistent filter's NIS is white, and a
tau below 1 from a short series' noise would narrow the band below the white one. On AR(1) chi-square series of
170 x 6 dof (tests/test_matrix3d_consistency.py) the band holds 95 % of the means at tau 2.9, the white one 76 %.

Measured on the nine matrix worlds, seeds 0-2 (bit-identical: the filter draws nothing on these scans; tables in
docs/backends.md): tau is 1.0-2.2 for the registrations' NIS, 1.0-2.1 for the fixes', 1.0-3.3 for the NEES, so the
innovations carry little scan-to-scan correlation (the NEES, an error that persists between corrections, more),
and the bands stay near the white ones: +-9-13 % for the registrations.
At ndt_independent_points 600 with the deskew's term (ndt_correction.deskew_covariance) no world is above a band;
four are below in the in-gate NDT NIS (0.67-0.85 per dof) and one in the NEES (0.865 against 0.870): the scenes'
errors differ ~2x against the Hessian's, more than the bands' +-9-13 %. (Before, at 70 without the term: five below in
the NIS, 0.69-0.88, four in the NEES, 0.73-0.84.) The test fails a wrongly trusted NDT: on in motion 5000 (too
trusting) puts the in-gate NDT NIS and the NEES above their bands (1.58, 3.57 per dof), 100 (too cautious) below (0.44,
0.42).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from prism_loc.geometry import quaternion_to_matrix
from prism_loc.sim3d.simulate import SimWorld3d

LEVEL = 0.95  # two-sided: the band holds 95 % of the means of a consistent filter


def mean_band(samples, dof: int, level: float = LEVEL) -> tuple:
    """(low, high) of the mean of `samples` chi-square(dof) draws at the two-sided `level` (`samples` a float or an
    array of them)."""
    tail = 0.5 * (1.0 - level)
    total = np.multiply(samples, dof)
    return chi2.ppf(tail, total) / samples, chi2.ppf(1.0 - tail, total) / samples


def autocovariance(series: np.ndarray) -> np.ndarray:
    """(N,) gamma_k = sum_t (x_t - mean)(x_t+k - mean) / N for k = 0 .. N-1 (the biased, positive-definite one)."""
    x = np.asarray(series, dtype=float)
    x = x - x.mean()
    spectrum = np.fft.rfft(x, 2 * len(x))  # zero-padded: no wrap-around
    return np.fft.irfft(spectrum * np.conj(spectrum), 2 * len(x))[: len(x)] / len(x)


def autocorrelation_time(series: np.ndarray) -> float:
    """tau >= 1 of `series` by Geyer's initial monotone sequence (see the module docstring)."""
    gamma = autocovariance(series)
    if gamma[0] <= 0.0:
        return 1.0  # a constant series: nothing to correlate
    pairs = gamma[: len(gamma) // 2 * 2].reshape(-1, 2).sum(axis=1)
    stop = np.flatnonzero(pairs <= 0.0)
    pairs = np.minimum.accumulate(pairs[: stop[0] if len(stop) else len(pairs)])
    return max(float(2.0 * pairs.sum() - gamma[0]) / float(gamma[0]), 1.0)


def effective_samples(series: np.ndarray) -> float:
    """len(series) / tau, tau its autocorrelation time (`autocorrelation_time`): the samples a band may count."""
    return len(series) / autocorrelation_time(series)


def innovations(
    state, source: str, since: float, exclude: tuple[float, float] | None = None, in_gate: bool = False
) -> tuple:
    """(d^2 (K,), dof) of the gated corrections of `source` ("gnss", "ndt") stamped at or after `since` s
    (absolute), those in `exclude` = [start, end) s left out (a jump the simulator put in the fixes); `in_gate`:
    only those within the gate's threshold (the chi-square truncated at gate_probability 0.999 has a mean 0.3 %
    below its dof, far inside the band)."""
    table = state.series[source].table()
    stamp, d2, threshold, dof = table[:, 0], table[:, 1], table[:, 2], table[:, 3]
    keep = np.isfinite(d2) & (stamp >= since)
    if exclude is not None:
        keep &= ~((stamp >= exclude[0]) & (stamp < exclude[1]))
    if in_gate:
        keep &= d2 <= threshold
    return d2[keep], int(dof[keep][0])


def pose_nees(session, world: SimWorld3d, since: float) -> np.ndarray:
    """(K,) e^T P^-1 e of base_link's pose (position m, world-axes rotation error rad: the filter's ROS-order
    covariance, frames.base_pose) at every filter update stamped at or after `since` s (absolute)."""
    updates = session.update_arrays()
    keep = updates.stamp >= since
    position, rotation = world.pose_at(updates.stamp[keep])
    estimate = np.stack([quaternion_to_matrix(q) for q in updates.orientation[keep]])
    # true = Exp(e_theta) estimate: e_theta = Log(R_true R_est^T), in the world's axes as the covariance's
    theta = Rotation.from_matrix(np.einsum("kij,klj->kil", rotation, estimate)).as_rotvec()
    error = np.concatenate([position - updates.position[keep], theta], axis=1)
    return np.einsum("ki,ki->k", error, np.linalg.solve(updates.pose_covariance[keep], error[..., None])[..., 0])

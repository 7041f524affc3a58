"""Consistency of a fusion3d replay against the simulator's truth: NIS of each source, NEES of base_link's pose.

Bar-Shalom, Li, Kirubarajan 2001 sec. 5.4.2: under a consistent filter the normalised innovation squared of an
m-dimensional correction, d^2 = r^T S^-1 r, is chi-square with m degrees of freedom, white in time, so the mean of
N of them lies in chi2.ppf([0.025, 0.975], N m) / N 95 % of the time; the normalised estimation error squared of
the pose, e^T P^-1 e over 6 dof, likewise. NIS comes from the filter's own record (`state().series`, the gate's
d^2 of every gated correction); NEES from the pose and covariance of every filter update against the truth.

NEES of successive updates is not white: one error persists over many updates (between two fixes, through an
outage), so N updates are fewer independent samples. `effective_samples` counts them as N / tau with tau the
integrated autocorrelation time of the NEES series (Sokal 1997, "Monte Carlo methods in statistical mechanics",
eq. 2.21: tau = 1 + 2 sum_k rho_k, the sum stopped at the first lag whose autocorrelation is not positive), and the
band is the chi-square band of that many samples: wider, and honest.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from prism_loc.geometry import quaternion_to_matrix
from prism_loc.sim3d.simulate import SimWorld3d

LEVEL = 0.95  # two-sided: the band holds 95 % of the means of a consistent filter


def mean_band(samples: float, dof: int, level: float = LEVEL) -> tuple[float, float]:
    """(low, high) of the mean of `samples` chi-square(dof) draws at the two-sided `level`."""
    tail = 0.5 * (1.0 - level)
    total = samples * dof
    return float(chi2.ppf(tail, total) / samples), float(chi2.ppf(1.0 - tail, total) / samples)


def effective_samples(series: np.ndarray) -> float:
    """len(series) / tau, tau the integrated autocorrelation time (see the module docstring); at least 1."""
    x = np.asarray(series, dtype=float)
    x = x - x.mean()
    variance = float(x @ x) / len(x)
    tau = 1.0
    for lag in range(1, len(x) // 2):
        rho = float(x[:-lag] @ x[lag:]) / len(x) / variance
        if rho <= 0.0:
            break
        tau += 2.0 * rho
    return max(len(x) / tau, 1.0)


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

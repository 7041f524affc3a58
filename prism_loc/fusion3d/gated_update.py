"""One correction of the ESKF through the chi-square gate, with the lock-out guard (gate.LockoutGuard).

After `lockout_rejections` rejections in a row of one source ("gnss" or "ndt") its next measurement is fused ungated,
the uncertainty first widened by its residual squared (position, and attitude for a pose), so that it is a one-sigma
innovation: a filter that drifted would otherwise refuse every later measurement as an outlier. Velocity and the IMU
biases are widened back to at least their first uncertainty (`prior_variance`): a filter locked out was wrong for
`lockout_rejections` measurements in a row, and what drove it there is in them too (the issue's start in motion kept
a velocity 1.5 m/s off and a gyro bias of 16 sigma at their small variances through every forced fix).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.fusion3d.eskf import DAB, DP, DTH, DV, DWB, Eskf
from prism_loc.fusion3d.gate import GateResult, LockoutGuard, gate
from prism_loc.fusion3d.measurements import Measurement


@dataclass(frozen=True)
class GatedUpdate:
    """What became of one measurement: fused (`accepted`), ungated by the guard (`forced`), and the gate's numbers
    (for a forced update, what the gate would have said)."""

    accepted: bool
    forced: bool
    checked: GateResult


def gated_update(
    filt: Eskf,
    m: Measurement,
    guard: LockoutGuard,
    source: str,
    lockout_rejections: int,
    gate_probability: float,
    prior_variance: np.ndarray | None = None,
) -> GatedUpdate:
    """Fuse `m` into `filt` through the gate at `gate_probability`, or ungated and widened when the guard says the
    source's lock-out is due; the guard counts the outcome. `prior_variance` (ERROR_DIM,): the first covariance's
    diagonal (seeding.prior_variance), the least velocity and bias variance after a lock-out; None: not widened."""
    forced = guard.due(source, lockout_rejections)
    if forced:
        # what the gate would have said, for the record: the update below is not gated
        checked = gate(m.residual, filt.innovation_covariance(m.jacobian, m.noise), gate_probability)
        filt.P[DP, DP] += np.diag(m.residual[:3] ** 2)
        if len(m.residual) == 6:
            filt.P[DTH, DTH] += np.eye(3) * float(m.residual[3:] @ m.residual[3:])
        if prior_variance is not None:
            for block in (DV, DAB, DWB):  # adding a diagonal keeps P positive definite
                filt.P[block, block] += np.diag(np.maximum(prior_variance[block] - np.diag(filt.P[block, block]), 0.0))
        outcome = filt.update(m.residual, m.jacobian, m.noise, gate_probability=None)
    else:
        outcome = filt.update(m.residual, m.jacobian, m.noise, gate_probability=gate_probability)
        checked = outcome.gate
    guard.record(source, outcome.accepted, forced)
    return GatedUpdate(outcome.accepted, forced, checked)


def refusal_message(source: str, stamp: float, update: GatedUpdate, m: Measurement, lockout_rejections: int) -> str:
    """The warning of a forced or rejected update of `source` at `stamp` s ("" for a gated, fused one)."""
    name = "GNSS fix" if source == "gnss" else "NDT registration"
    if update.forced:
        return (
            f"{name} at {stamp:.3f} s fused ungated after {lockout_rejections} consecutive gate rejections "
            f"(gate_lockout_rejections): uncertainty widened to its residual {np.linalg.norm(m.residual[:3]):.2f} m"
        )
    if not update.accepted:
        return (
            f"{name} at {stamp:.3f} s rejected by the gate: Mahalanobis^2 "
            f"{update.checked.mahalanobis_squared:.1f} > {update.checked.threshold:.1f} (gate_probability)"
        )
    return ""

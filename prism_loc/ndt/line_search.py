"""Step lengths along a search direction: More and Thuente 1994 (as PCL's NDT), and plain backtracking.

Both minimise phi(a) = f(x + a d) along a descent direction d (phi'(0) < 0); NDT registration passes
f = -score. `evaluate(a)` returns (phi(a), phi'(a)) and may keep what it computed (the registration keeps the
score and gradient at the accepted step).

`more_thuente` follows PCL's `NormalDistributionsTransform::computeStepLengthMT` (pcl/registration/impl/ndt.hpp)
line by line: the auxiliary function psi(a) = phi(a) - phi(0) - mu phi'(0) a (More-Thuente eq. 2.1 / PCL's
`auxilaryFunction_PsiMT`), the trial value selection of More-Thuente sec. 4 (`trialValueSelectionMT`) and the
interval update (`updateIntervalMT`), with PCL's constants mu = 1e-4, nu = 0.9 and at most 10 trials.
"""

from __future__ import annotations

import math
from collections.abc import Callable

MU = 1.0e-4  # sufficient decrease (More-Thuente eq. 1.1; PCL's mu)
NU = 0.9  # curvature condition (More-Thuente eq. 1.2; PCL's nu)
MAX_TRIALS = 10  # PCL's max_step_iterations


def _psi(a: float, f_a: float, f_0: float, g_0: float, mu: float = MU) -> float:
    return f_a - f_0 - mu * g_0 * a


def _dpsi(g_a: float, g_0: float, mu: float = MU) -> float:
    return g_a - mu * g_0


def _cubic(a_l: float, f_l: float, g_l: float, a_t: float, f_t: float, g_t: float) -> float:
    """The minimiser of the cubic interpolating f and g at a_l and a_t (More-Thuente sec. 4, PCL's a_c)."""
    z = 3.0 * (f_t - f_l) / (a_t - a_l) - g_t - g_l
    w = math.sqrt(max(z * z - g_t * g_l, 0.0))
    return a_l + (a_t - a_l) * (w - g_l - z) / (g_t - g_l + 2.0 * w)


def trial_value(a_l, f_l, g_l, a_u, f_u, g_u, a_t, f_t, g_t) -> float:  # noqa: ANN001 (nine floats)
    """The next trial step, More-Thuente sec. 4 cases 1-4 (PCL's trialValueSelectionMT, PCL 1.13: a trial at
    a_l, e.g. clamped to step_max twice, goes to case 4; at both ends it stays)."""
    if a_t == a_l and a_t == a_u:
        return a_t
    if a_t == a_l:
        return a_t if a_t == a_u else _cubic(a_u, f_u, g_u, a_t, f_t, g_t)
    if f_t > f_l:  # case 1: a higher value, the minimum is bracketed; take the closer of cubic and quadratic
        a_c = _cubic(a_l, f_l, g_l, a_t, f_t, g_t)
        a_q = a_l - 0.5 * (a_l - a_t) * g_l / (g_l - (f_l - f_t) / (a_l - a_t))
        return a_c if abs(a_c - a_l) < abs(a_q - a_l) else 0.5 * (a_q + a_c)
    if g_t * g_l < 0:  # case 2: the derivatives change sign, bracketed; cubic or secant
        a_c = _cubic(a_l, f_l, g_l, a_t, f_t, g_t)
        a_s = a_l - (a_l - a_t) / (g_l - g_t) * g_l
        return a_c if abs(a_c - a_t) >= abs(a_s - a_t) else a_s
    if abs(g_t) <= abs(g_l):  # case 3: the derivative shrinks; extrapolate, safeguarded towards a_u
        a_c = _cubic(a_l, f_l, g_l, a_t, f_t, g_t)
        a_s = a_l - (a_l - a_t) / (g_l - g_t) * g_l
        nxt = a_c if abs(a_c - a_t) < abs(a_s - a_t) else a_s
        if a_t > a_l:
            return min(a_t + 0.66 * (a_u - a_t), nxt)
        return max(a_t + 0.66 * (a_u - a_t), nxt)
    if a_t == a_u:  # PCL divides by zero here; the trial cannot move
        return a_t
    return _cubic(a_u, f_u, g_u, a_t, f_t, g_t)  # case 4: the derivative does not shrink; cubic with a_u


def update_interval(a_l, f_l, g_l, a_u, f_u, g_u, a_t, f_t, g_t):  # noqa: ANN001, ANN201
    """More-Thuente's updating algorithm (PCL's updateIntervalMT): the new (a_l, f_l, g_l, a_u, f_u, g_u) and
    whether the interval has converged (none of the three cases applied)."""
    if f_t > f_l:
        return (a_l, f_l, g_l, a_t, f_t, g_t), False
    if g_t * (a_l - a_t) > 0:
        return (a_t, f_t, g_t, a_u, f_u, g_u), False
    if g_t * (a_l - a_t) < 0:
        return (a_t, f_t, g_t, a_l, f_l, g_l), False
    return (a_l, f_l, g_l, a_u, f_u, g_u), True


def more_thuente(
    evaluate: Callable[[float], tuple[float, float]],
    f_0: float,
    g_0: float,
    step_init: float,
    step_min: float,
    step_max: float,
) -> tuple[float, int]:
    """(step, trials) along a descent direction (g_0 = phi'(0) < 0) from step_init, clamped to
    [step_min, step_max]; stops when psi(a) <= 0 and phi'(a) <= -nu phi'(0) hold (PCL's test, a sufficient
    decrease and a curvature condition), the interval has converged, or after MAX_TRIALS further trials."""
    if not g_0 < 0:
        raise ValueError(f"phi'(0) must be < 0 (a descent direction), got {g_0}")
    # the interval [a_l, a_u] starts at 0 with psi's values (psi(0) = 0, psi'(0) = (1 - mu) g_0)
    a_l = a_u = 0.0
    f_l = f_u = _psi(0.0, f_0, f_0, g_0)
    g_l = g_u = _dpsi(g_0, g_0)
    interval_converged = step_max - step_min < 0
    open_interval = True
    a_t = max(min(step_init, step_max), step_min)
    f_t, g_t = evaluate(a_t)
    psi_t, dpsi_t = _psi(a_t, f_t, f_0, g_0), _dpsi(g_t, g_0)
    trials = 0
    while not interval_converged and trials < MAX_TRIALS and not (psi_t <= 0 and g_t <= -NU * g_0):
        if open_interval:
            a_t = trial_value(a_l, f_l, g_l, a_u, f_u, g_u, a_t, psi_t, dpsi_t)
        else:
            a_t = trial_value(a_l, f_l, g_l, a_u, f_u, g_u, a_t, f_t, g_t)
        a_t = max(min(a_t, step_max), step_min)
        f_t, g_t = evaluate(a_t)
        psi_t, dpsi_t = _psi(a_t, f_t, f_0, g_0), _dpsi(g_t, g_0)
        if open_interval and psi_t <= 0 and dpsi_t >= 0:
            # More-Thuente: once psi <= 0 and psi' >= 0, switch from psi to phi itself
            open_interval = False
            f_l += f_0 - MU * g_0 * a_l
            g_l += MU * g_0
            f_u += f_0 - MU * g_0 * a_u
            g_u += MU * g_0
        if open_interval:
            (a_l, f_l, g_l, a_u, f_u, g_u), interval_converged = update_interval(
                a_l, f_l, g_l, a_u, f_u, g_u, a_t, psi_t, dpsi_t
            )
        else:
            (a_l, f_l, g_l, a_u, f_u, g_u), interval_converged = update_interval(
                a_l, f_l, g_l, a_u, f_u, g_u, a_t, f_t, g_t
            )
        trials += 1
    return a_t, trials


def backtracking(
    evaluate: Callable[[float], tuple[float, float]],
    f_0: float,
    g_0: float,
    step_init: float,
    step_min: float,
    step_max: float,
    shrink: float = 0.5,
) -> tuple[float, int]:
    """(step, trials): from min(step_init, step_max), multiply by `shrink` until the Armijo condition
    phi(a) <= phi(0) + mu a phi'(0) holds (Nocedal & Wright 2006 alg. 3.1), or a reaches step_min."""
    if not g_0 < 0:
        raise ValueError(f"phi'(0) must be < 0 (a descent direction), got {g_0}")
    a = max(min(step_init, step_max), step_min)
    trials = 0
    while True:
        f_a, _ = evaluate(a)
        if f_a <= f_0 + MU * a * g_0 or a <= step_min or trials >= MAX_TRIALS:
            return a, trials
        a = max(a * shrink, step_min)
        trials += 1

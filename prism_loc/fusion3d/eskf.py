"""The error-state Kalman filter of an IMU-driven body (Solà 2017, "Quaternion kinematics for the error-state Kalman
filter", arXiv:1711.02508, sec. 5 and 6).

Nominal state x: position p (3,) m and velocity v (3,) m/s in the world (ENU), orientation q (4,) x y z w with
R(q) world <- body, accelerometer bias a_b (3,) m/s^2 and gyro bias w_b (3,) rad/s, both in the body frame. Gravity is
known: g = [0, 0, -9.80665] m/s^2 in ENU. The body is the IMU's frame.

Error state dx (15,) = [dp, dv, dtheta, da_b, dw_b], with dtheta local (right) as Solà sec. 5: the true orientation is
q * Exp(dtheta). P is its (15, 15) covariance.

`propagate` integrates one IMU interval (specific force a_m, body rate w_m, held over dt) with the mid-point rule in
rotation: the specific force is rotated by the orientation at the interval's middle, q * Exp(w dt / 2), instead of
Solà eq. 260's Euler start-of-interval R; position and velocity then follow eq. 260 with that rotation. Its error
Jacobian Fx is the exact one of this discrete step (Solà eq. 269 is its first-order form); the noise enters as
Fi Qi Fi^T (eqs. 270-271) with the densities integrated over dt, plus optional turn terms that grow with the angle
turned (`process_noise`).
`propagate_batch` does the same over the samples between two corrections, in one call of the numba kernel of
propagate_numba.py when numba is installed (`use_numba(False)` forces this module's numpy, the reference).
`update` is the Kalman update (eqs. 274-276, Joseph form), the error injection (eqs. 282-283) and the reset (eqs.
285-287), behind an optional chi-square gate (gate.py).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np

from prism_loc.fusion3d.gate import GateResult, gate
from prism_loc.fusion3d.so3 import box_plus, exp_matrix, exp_quaternion, right_jacobian, rotation_matrix, skew
from prism_loc.geometry import quaternion_multiply
from prism_loc.numba_switch import NumbaSwitch

STANDARD_GRAVITY = 9.80665  # m/s^2 (CGPM 1901)
ERROR_DIM = 15
# Blocks of the error state (15,): dp, dv, dtheta, da_b, dw_b.
DP, DV, DTH, DAB, DWB = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))

_switch = NumbaSwitch("prism_loc.fusion3d.propagate_numba")
# use_numba(True): batches propagated by the numba kernel (the default); False: by the numpy reference
use_numba = _switch.use


def propagation_kernel() -> ModuleType | None:
    """The `propagate_numba` module, or None when use_numba(False) is set or numba is not installed."""
    return _switch.kernels()


@dataclass
class NominalState:
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m, world
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m/s, world
    q: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))  # x y z w, world <- body
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m/s^2, body
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s, body

    def copy(self) -> NominalState:
        return copy.deepcopy(self)


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise: white-noise densities and bias random walks (the datasheet / Allan-variance
    numbers, Kalibr's `accelerometer_noise_density` etc.)."""

    accel_noise_density: float = 0.0  # m/s^2/sqrt(Hz)
    gyro_noise_density: float = 0.0  # rad/s/sqrt(Hz)
    accel_bias_random_walk: float = 0.0  # m/s^3/sqrt(Hz)
    gyro_bias_random_walk: float = 0.0  # rad/s^2/sqrt(Hz)
    gyro_turn_std: float = 0.0  # rad/sqrt(rad): attitude noise per square root of the angle turned (process_noise)
    accel_turn_std: float = 0.0  # m/s/sqrt(rad): velocity noise per square root of the angle turned (process_noise)


@dataclass(frozen=True)
class UpdateOutcome:
    accepted: bool
    gate: GateResult | None  # None: the update was not gated
    correction: np.ndarray | None  # (15,) the injected error dx, None when rejected


def inject(state: NominalState, dx: np.ndarray) -> NominalState:
    """x (+) dx, Solà eqs. 282-283: vectors add, the orientation takes the local increment q * Exp(dtheta)."""
    return NominalState(
        p=state.p + dx[DP],
        v=state.v + dx[DV],
        q=box_plus(state.q, dx[DTH]),
        accel_bias=state.accel_bias + dx[DAB],
        gyro_bias=state.gyro_bias + dx[DWB],
    )


def reset_jacobian(dtheta: np.ndarray) -> np.ndarray:
    """(15, 15) G of the ESKF reset, Solà eq. 287: identity but I - [dtheta / 2]x in the orientation block."""
    g = np.eye(ERROR_DIM)
    g[DTH, DTH] = np.eye(3) - skew(0.5 * np.asarray(dtheta, dtype=float))
    return g


def nominal_step(
    state: NominalState, accel: np.ndarray, gyro: np.ndarray, dt: float, gravity: np.ndarray
) -> NominalState:
    """One mid-point step of the nominal kinematics (Solà eq. 260 with the rotation at mid-interval)."""
    a = np.asarray(accel, dtype=float) - state.accel_bias
    w = np.asarray(gyro, dtype=float) - state.gyro_bias
    r_mid = rotation_matrix(state.q) @ exp_matrix(0.5 * dt * w)
    acc = r_mid @ a + gravity  # world acceleration, eq. 260's R (a_m - a_b) + g
    q = quaternion_multiply(state.q, exp_quaternion(w * dt))
    return NominalState(
        p=state.p + state.v * dt + 0.5 * dt * dt * acc,
        v=state.v + acc * dt,
        q=q / np.linalg.norm(q),
        accel_bias=state.accel_bias.copy(),
        gyro_bias=state.gyro_bias.copy(),
    )


def transition_jacobian(state: NominalState, accel: np.ndarray, gyro: np.ndarray, dt: float) -> np.ndarray:
    """(15, 15) Fx = d(dx') / d(dx) of `nominal_step`, derived as Solà derives eq. 269 but for the mid-point step.

    With a = a_m - a_b, w = w_m - w_b, Rh = Exp(w dt / 2), R_mid = R Rh and the true orientation q Exp(dtheta):
      d(acc) = -R [Rh a]x dtheta - R_mid da_b + R_mid [a]x Jr(w dt / 2) (dt / 2) dw_b
      dp' = dp + dv dt + d(acc) dt^2 / 2,   dv' = dv + d(acc) dt          (eq. 269: -R [a]x dt, -R dt to first order)
      dtheta' = Exp(w dt)^T dtheta - Jr(w dt) dt dw_b                      (eq. 269: R{w dt}^T, -I dt)
    """
    a = np.asarray(accel, dtype=float) - state.accel_bias
    w = np.asarray(gyro, dtype=float) - state.gyro_bias
    r = rotation_matrix(state.q)
    r_half = exp_matrix(0.5 * dt * w)
    r_mid = r @ r_half
    d_acc_dtheta = -r @ skew(r_half @ a)
    d_acc_dab = -r_mid
    d_acc_dwb = r_mid @ skew(a) @ right_jacobian(0.5 * dt * w) * (0.5 * dt)
    fx = np.eye(ERROR_DIM)
    fx[DP, DV] = np.eye(3) * dt
    for block, d_acc in ((DTH, d_acc_dtheta), (DAB, d_acc_dab), (DWB, d_acc_dwb)):
        fx[DP, block] = 0.5 * dt * dt * d_acc
        fx[DV, block] = dt * d_acc
    fx[DTH, DTH] = exp_matrix(w * dt).T
    fx[DTH, DWB] = -right_jacobian(w * dt) * dt
    return fx


def process_noise(noise: ImuNoise, dt: float, rate: np.ndarray | None = None) -> np.ndarray:
    """(15, 15) Fi Qi Fi^T, Solà eqs. 270-271: Fi puts the 12 impulses on dv, dtheta, da_b, dw_b, and

    Qi = diag(V_i, Theta_i, A_i, Omega_i) = diag(n_a^2 dt, n_w^2 dt, b_a^2 dt, b_w^2 dt) I3: Solà's sigma^2 dt^2 with
    his discrete std sigma = density / sqrt(dt), i.e. the white noise of density n integrated over dt.

    With `rate` (3,) rad/s, the body rate (bias removed), Theta_i also takes s^2 |w_k| dt on each gyro axis k for
    s = `gyro_turn_std`: an angle random walk in the angle turned rather than in time, so a turn of angle A about an
    axis adds s sqrt(A) of attitude std there whatever its duration (a gyro's scale-factor and axis-misalignment
    errors grow with the rotation, which a white-noise density, growing with time, cannot express).
    """
    q = np.zeros((ERROR_DIM, ERROR_DIM))
    for block, density in (
        (DV, noise.accel_noise_density),
        (DTH, noise.gyro_noise_density),
        (DAB, noise.accel_bias_random_walk),
        (DWB, noise.gyro_bias_random_walk),
    ):
        q[block, block] = np.eye(3) * (density * density * dt)
    if rate is not None:
        rate = np.abs(np.asarray(rate, dtype=float))
        q[DTH, DTH] += np.diag(noise.gyro_turn_std**2 * rate * dt)
        q[DV, DV] += np.eye(3) * (noise.accel_turn_std**2 * float(np.linalg.norm(rate)) * dt)
    return q


class Eskf:
    """Nominal state + error covariance; `propagate` per IMU interval, `update` per measurement."""

    def __init__(
        self,
        state: NominalState,
        covariance: np.ndarray,
        noise: ImuNoise,
        gravity: float = STANDARD_GRAVITY,
    ) -> None:
        covariance = np.asarray(covariance, dtype=float)
        if covariance.shape != (ERROR_DIM, ERROR_DIM):
            raise ValueError(f"covariance shape {covariance.shape}: expected (15, 15)")
        self.x = state.copy()
        self.P = 0.5 * (covariance + covariance.T)
        self.noise = noise
        self.gravity = np.array([0.0, 0.0, -float(gravity)])
        self.accepted = 0
        self.rejected = 0

    def propagate(self, accel: np.ndarray, gyro: np.ndarray, dt: float) -> None:
        """Advance by one IMU interval of dt s: accel (3,) m/s^2 specific force, gyro (3,) rad/s, both body frame."""
        if not dt > 0.0:
            raise ValueError(f"dt {dt}: expected > 0 s")
        fx = transition_jacobian(self.x, accel, gyro, dt)
        rate = np.asarray(gyro, dtype=float) - self.x.gyro_bias
        self.x = nominal_step(self.x, accel, gyro, dt, self.gravity)
        p = fx @ self.P @ fx.T + process_noise(self.noise, dt, rate)  # Solà eq. 268's P <- Fx P Fx^T + Fi Qi Fi^T
        self.P = 0.5 * (p + p.T)

    def propagate_batch(self, accels: np.ndarray, gyros: np.ndarray, dts: np.ndarray) -> None:
        """`propagate` over K intervals in order: accels, gyros (K, 3) (m/s^2, rad/s, body frame), dts (K,) s."""
        accels = np.ascontiguousarray(accels, dtype=float).reshape(-1, 3)
        gyros = np.ascontiguousarray(gyros, dtype=float).reshape(-1, 3)
        dts = np.ascontiguousarray(dts, dtype=float).reshape(-1)
        if not len(accels) == len(gyros) == len(dts):
            raise ValueError(f"{len(accels)} accels, {len(gyros)} gyros, {len(dts)} dts: expected as many of each")
        kernel = propagation_kernel()
        if kernel is None:
            for accel, gyro, dt in zip(accels, gyros, dts, strict=True):
                self.propagate(accel, gyro, float(dt))
            return
        if not np.all(dts > 0.0):
            raise ValueError(f"dt {dts[~(dts > 0.0)][0]}: expected > 0 s")
        n = self.noise
        densities = (n.accel_noise_density, n.gyro_noise_density, n.accel_bias_random_walk, n.gyro_bias_random_walk)
        # squared in Python as process_noise squares them, so the kernel's products are process_noise's
        densities_sq = np.array([d * d for d in densities])
        turn_var = np.array([n.gyro_turn_std**2, n.accel_turn_std**2])
        x = self.x
        p, v, q, cov = x.p.astype(float), x.v.astype(float), x.q.astype(float), self.P.copy()
        kernel.propagate_samples(p, v, q, x.accel_bias.astype(float), x.gyro_bias.astype(float), cov, accels, gyros,
                                 dts, self.gravity, densities_sq, turn_var, kernel.POWERS)  # fmt: skip
        self.x = NominalState(p=p, v=v, q=q, accel_bias=x.accel_bias.copy(), gyro_bias=x.gyro_bias.copy())
        self.P = cov

    def innovation_covariance(self, jacobian: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """S = H P H^T + R (m, m)."""
        h = np.asarray(jacobian, dtype=float)
        s = h @ self.P @ h.T + np.asarray(noise, dtype=float)
        return 0.5 * (s + s.T)

    def update(
        self,
        residual: np.ndarray,
        jacobian: np.ndarray,
        noise: np.ndarray,
        gate_probability: float | None = None,
    ) -> UpdateOutcome:
        """Fuse a measurement: residual r = y - h(x) (m,), H = dh / d(dx) (m, 15), R (m, m).

        With `gate_probability`, a residual outside the chi-square gate is not fused and counted in `rejected`.
        """
        r = np.asarray(residual, dtype=float).reshape(-1)
        h = np.asarray(jacobian, dtype=float).reshape(len(r), ERROR_DIM)
        v = np.asarray(noise, dtype=float).reshape(len(r), len(r))
        s = self.innovation_covariance(h, v)
        checked = None
        if gate_probability is not None:
            checked = gate(r, s, gate_probability)
            if not checked.accepted:
                self.rejected += 1
                return UpdateOutcome(False, checked, None)
        # K = P H^T S^-1 (Solà eq. 274), by a solve: S is symmetric, so K^T = S^-1 H P.
        k = np.linalg.solve(s, h @ self.P).T
        dx = k @ r  # eq. 275
        i_kh = np.eye(ERROR_DIM) - k @ h
        p = i_kh @ self.P @ i_kh.T + k @ v @ k.T  # eq. 276 in Joseph form: symmetric PSD whatever the rounding
        self.x = inject(self.x, dx)  # eqs. 282-283
        g = reset_jacobian(dx[DTH])  # eqs. 285-287: dx <- 0, P <- G P G^T
        p = g @ p @ g.T
        self.P = 0.5 * (p + p.T)
        self.accepted += 1
        return UpdateOutcome(True, checked, dx)

    def pose_covariance_ros(self) -> np.ndarray:
        """(6, 6) over x y z and rotations about the world's x y z axes (ROS PoseWithCovariance): the local dtheta
        becomes the global R dtheta (q Exp(dtheta) = Exp(R dtheta) q, Solà eq. 186)."""
        j = np.zeros((6, ERROR_DIM))
        j[0:3, DP] = np.eye(3)
        j[3:6, DTH] = rotation_matrix(self.x.q)
        cov = j @ self.P @ j.T
        return 0.5 * (cov + cov.T)

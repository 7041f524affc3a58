"""The numba kernel of the IMU propagation (fusion3d/propagate_numba.py) against the numpy reference (eskf.py)."""

from __future__ import annotations

import numpy as np
import pytest
from test_fusion3d_localizer import DATUM, _run

from prism_loc import params as P
from prism_loc.fusion3d import eskf
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.messages import Imu

pytest.importorskip("numba")

# The kernel repeats the reference's operations in its order and hands its matrix products to BLAS as numpy does:
# on the project's machine the two agree to the bit (evaluate's fusion3d outputs on maps/sample3d are byte-identical).
# Another BLAS build may round a product's last bit differently; over these few hundred samples such differences stay
# ~1e-15 relative, so 1e-12 bounds them with room and still fails on any real difference in the arithmetic.
RTOL = 1e-12


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _samples(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turning and accelerating samples; then rates equal to the bias (Exp's and Jr's small-angle branches at
    w = 0) and rates 1e-4 rad/s from it (Jr's series below 1e-5 rad a step, Rodrigues above 1e-8)."""
    accels = rng.normal(0.0, 1.0, (count, 3)) + np.array([0.0, 0.0, eskf.STANDARD_GRAVITY])
    gyros = rng.normal(0.0, 0.5, (count, 3))
    dts = 0.005 + rng.uniform(0.0, 1e-4, count)
    return accels, gyros, dts


@pytest.mark.parametrize("turn_std", [0.0, 0.02])
def test_batch_kernel_matches_the_numpy_propagation(turn_std):
    rng = np.random.default_rng(3)
    noise = eskf.ImuNoise(0.02, 0.002, 1e-3, 1e-4, turn_std, 2 * turn_std)
    q = rng.normal(size=4)
    state = eskf.NominalState(rng.normal(size=3), rng.normal(size=3), q / np.linalg.norm(q), 0.05 * rng.normal(size=3),
                              0.003 * rng.normal(size=3))  # fmt: skip
    root = rng.normal(size=(15, 15))
    covariance = 1e-3 * root @ root.T
    accels, gyros, dts = _samples(rng, 300)
    gyros[200:230] = state.gyro_bias  # w = 0 exactly
    gyros[230:260] = state.gyro_bias + 1e-4
    reference, batched = eskf.Eskf(state, covariance, noise), eskf.Eskf(state, covariance, noise)
    for accel, gyro, dt in zip(accels, gyros, dts, strict=True):
        reference.propagate(accel, gyro, float(dt))
    assert eskf.propagation_kernel() is not None
    batched.propagate_batch(accels[:100], gyros[:100], dts[:100])  # two batches: a boundary changes nothing
    batched.propagate_batch(accels[100:], gyros[100:], dts[100:])
    for name in ("p", "v", "q"):
        assert _relative(getattr(batched.x, name), getattr(reference.x, name)) <= RTOL, name
    assert _relative(batched.P, reference.P) <= RTOL
    assert np.array_equal(batched.x.gyro_bias, state.gyro_bias)  # propagation leaves the biases
    # a meaningful comparison: 1.5 s of turning moved the state and grew P
    assert np.linalg.norm(reference.x.p - state.p) > 1.0 and np.trace(reference.P) > np.trace(covariance)


def test_batch_rejects_a_non_positive_interval():
    filt = eskf.Eskf(eskf.NominalState(), np.eye(15), eskf.ImuNoise())
    with pytest.raises(ValueError, match="dt 0.0: expected > 0 s"):
        filt.propagate_batch(np.zeros((2, 3)), np.zeros((2, 3)), np.array([0.005, 0.0]))
    with pytest.raises(ValueError, match="2 accels, 2 gyros, 3 dts: expected as many of each"):
        filt.propagate_batch(np.zeros((2, 3)), np.zeros((2, 3)), np.full(3, 0.005))


def _drive(use_numba: bool) -> tuple:
    """The localizer over 8 s of IMU + GNSS (fused from 5.6 s on, after the initializer's still window and 3 m yaw
    track), then new IMU noise and 0.5 s more IMU: its state at the end."""
    previous = eskf.use_numba(use_numba)
    try:
        params = P.replace(Fusion3dParams(), datum_latitude=DATUM[0], datum_longitude=DATUM[1],
                           datum_altitude=DATUM[2], imu_frame_id="imu", yaw_track_min_distance=3.0)  # fmt: skip
        loc = Fusion3dLocalizer(params)
        results = _run(loc, duration=8.0)
        loc.set_params(P.replace(params, accel_noise_density=0.2))  # the pending samples keep the old noise
        for k in range(1, 51):
            loc.add_imu(Imu(8.0 + 0.01 * k, "imu", np.array([0, 0, 0, 1.0]), np.array([0.0, 0.0, 0.1]),
                            np.array([0.5, 0.0, 9.8])))  # fmt: skip
        state = loc.state()
    finally:
        eskf.use_numba(previous)
    fused = [r.position for _, r, _ in results if r is not None]
    return state, np.array(fused)


def test_localizer_batches_give_the_per_sample_numbers():
    numba_state, numba_fixes = _drive(True)
    numpy_state, numpy_fixes = _drive(False)
    assert numba_state.initialized and len(numba_fixes) == len(numpy_fixes) > 20
    assert _relative(numba_fixes, numpy_fixes) <= RTOL
    assert _relative(numba_state.position, numpy_state.position) <= RTOL
    assert _relative(numba_state.orientation, numpy_state.orientation) <= RTOL
    assert _relative(numba_state.pose_covariance, numpy_state.pose_covariance) <= RTOL

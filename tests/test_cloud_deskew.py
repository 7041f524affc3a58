"""Deskewing against analytic sweeps: a robot driving at v and turning at w sees a static point at time t in its
frame at t; deskew must give back the point in the frame at the stamp, exactly for exact motion models."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from prism_loc.cloud import ConstantTwist, PoseTrack, deskew, se3_exp
from prism_loc.geometry import quaternion_multiply, quaternion_to_matrix

V, W = 2.0, 1.5  # m/s forward, rad/s yaw rate: 0.2 m and 8.6 deg over a 0.1 s sweep


def rz(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros((len(yaw), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -s, s, c, 1.0
    return r


def unicycle(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose at t of a robot starting at the origin with yaw 0, at V along its x and W about its z (an arc)."""
    position = np.stack([V / W * np.sin(W * t), V / W * (1.0 - np.cos(W * t)), np.zeros_like(t)], axis=1)
    return rz(W * t), position


def observe(world: np.ndarray, rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Fixed-frame points as the sensor at (rotation, position) measures them: R^T (P - p)."""
    return np.einsum("kji,kj->ki", rotation, world - position)


def sweep(n: int, start: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform([-20, -20, -2], [20, 20, 5], (n, 3)), np.sort(rng.uniform(start, start + 0.1, n))


@pytest.mark.parametrize("start", [0.0, -0.05, -0.1])  # stamp at the sweep's start, middle, end
def test_constant_twist_deskews_a_unicycle_arc_exactly(start: float) -> None:
    world, times = sweep(500, start)  # world: the points in the sensor frame at the stamp (t = 0)
    seen = observe(world, *unicycle(times))
    got = deskew(seen, times, ConstantTwist(np.array([V, 0.0, 0.0]), np.array([0.0, 0.0, W])))
    np.testing.assert_allclose(got, world, rtol=0, atol=1e-9)
    assert np.abs(seen - world).max() > 0.2  # the skew being removed: up to 0.2 m + 8.6 deg at 20 m


def test_constant_twist_in_a_tilted_sensor_frame_is_still_exact() -> None:
    # The same arc seen by a sensor mounted rotated by Q: its body twist is (Q^T v, Q^T w), its points Q^T p
    # and the deskewed cloud Q^T P. Exercises all three axes of the SE(3) exponential.
    q = np.array([0.3, -0.5, 0.2, 0.78])
    big_q = quaternion_to_matrix(q / np.linalg.norm(q))
    world, times = sweep(300, 0.0)
    seen = observe(world, *unicycle(times)) @ big_q  # rows: Q^T p
    twist = ConstantTwist(big_q.T @ [V, 0.0, 0.0], big_q.T @ [0.0, 0.0, W])
    np.testing.assert_allclose(deskew(seen, times, twist), world @ big_q, rtol=0, atol=1e-9)


def test_se3_exp_small_angles_use_the_series() -> None:
    # theta = W t = 1e-6 rad (< 1e-4: the series branch). x = V t sin(theta)/theta, y = V t (1 - cos theta)/theta.
    t, w = 0.1, 1e-5
    rotation, position = se3_exp(np.array([[V * t, 0.0, 0.0]]), np.array([[0.0, 0.0, w * t]]))
    theta = w * t
    # the series of those to theta^3: the next terms are theta^4 / 120 and theta^5 / 720 relative, 1e-24
    expected = [V * t * (1 - theta**2 / 6), V * t * theta / 2 * (1 - theta**2 / 12), 0.0]
    np.testing.assert_allclose(position[0], expected, rtol=1e-15)
    np.testing.assert_allclose(rotation[0], rz(np.array([theta]))[0], rtol=0, atol=1e-16)
    # both branches meet at 1e-4 rad
    lo = se3_exp(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 0.99999e-4, 0.0]]))
    hi = se3_exp(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 1.00001e-4, 0.0]]))
    np.testing.assert_allclose(lo[1], hi[1], rtol=0, atol=1e-8)  # 2e-9 rad apart: only that moves them


def test_pose_track_is_exact_for_constant_velocity_and_rate_about_a_fixed_axis() -> None:
    # In odom: position p0 + u t, rotation R0 Rz(W t); sampled at 1000.00 and 1000.05 s only, so the sweep to
    # 1000.1 s is half interpolated, half extrapolated. Lerp and slerp are exact for this motion.
    stamp = 1000.0
    q0 = np.array([0.0, 0.0, np.sin(0.4), np.cos(0.4)])  # yaw 0.8 rad in odom
    p0, u = np.array([5.0, -3.0, 0.5]), np.array([1.2, 0.7, 0.05])

    def truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt = t - stamp
        return quaternion_to_matrix(q0)[None] @ rz(W * dt), p0 + dt[:, None] * u

    knots = np.array([stamp, stamp + 0.05])
    yaw = W * (knots - stamp)
    q = quaternion_multiply(q0, np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1))
    track = PoseTrack(knots, p0 + (knots - stamp)[:, None] * u, q)
    rng = np.random.default_rng(5)
    odom_points = rng.uniform(-30, 30, (400, 3))
    times = np.sort(rng.uniform(0.0, 0.1, 400))  # relative to the stamp
    seen = observe(odom_points, *truth(stamp + times))
    r_stamp, p_stamp = truth(np.array([stamp]))
    expected = observe(odom_points, np.repeat(r_stamp, 400, 0), p_stamp)
    np.testing.assert_allclose(deskew(seen, times, track, stamp=stamp), expected, rtol=0, atol=1e-9)


def test_pose_track_on_an_arc_errs_by_at_most_the_chord_sagitta() -> None:
    # Samples of the unicycle every dt: slerp is exact (constant yaw rate), lerp cuts the arc's chord, at most
    # the sagitta r (1 - cos(W dt / 2)) = (V / W)(1 - cos(0.01875)) = 2.3e-4 m from the arc for dt = 0.025 s.
    dt = 0.025
    knots = np.arange(-0.025, 0.15, dt)
    _, positions = unicycle(knots)
    quaternions = np.stack([0 * knots, 0 * knots, np.sin(W * knots / 2), np.cos(W * knots / 2)], axis=1)
    world, times = sweep(2000, 0.0)
    got = deskew(observe(world, *unicycle(times)), times, PoseTrack(knots, positions, quaternions))
    error = np.linalg.norm(got - world, axis=1)
    sagitta = V / W * (1.0 - np.cos(W * dt / 2))
    assert error.max() <= sagitta * (1 + 1e-9)
    assert error.max() > 0.9 * sagitta  # points mid-segment come near the bound: the bound is tight


def test_no_motion_leaves_points_unchanged_and_float32_stays_float32() -> None:
    points = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
    times = np.linspace(0, 0.1, 50)
    still = PoseTrack(np.array([0.0]), np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 0.0, 0.6, 0.8]]))
    out = deskew(points, times, still)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, points, rtol=0, atol=1e-6)  # float32 rounding after the 1,2,3 m round trip
    assert deskew(np.zeros((0, 3), np.float32), np.zeros(0), still).shape == (0, 3)


def test_motion_is_evaluated_once_per_distinct_time() -> None:
    # An Ouster sweep: 1024 column times shared by 128 beams each.
    calls = []
    twist = ConstantTwist(np.array([V, 0.0, 0.0]), np.array([0.0, 0.0, W]))

    def counted(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls.append(len(t))
        return twist(t)

    times = np.tile(np.arange(1024) * (0.1 / 1024), 128)
    points = np.random.default_rng(2).normal(size=(len(times), 3)) * 10
    np.testing.assert_allclose(deskew(points, times, counted), deskew(points, times, twist), rtol=0, atol=0)
    assert sorted(calls) == [1, 1024]


def test_bad_inputs_are_refused() -> None:
    twist = ConstantTwist(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"points \(4, 2\) and times \(4,\)"):
        deskew(np.zeros((4, 2)), np.zeros(4), twist)
    with pytest.raises(ValueError, match="times must be finite"):
        deskew(np.zeros((2, 3)), np.array([0.0, np.nan]), twist)
    with pytest.raises(ValueError, match="strictly increasing"):
        PoseTrack(np.array([0.0, 0.0]), np.zeros((2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)))


@pytest.mark.parametrize("angular", [(0.0, 0.0, 0.0), (1e-5, -2e-6, 3e-6), (0.3, -0.2, 1.5)])  # still, series, fast
@pytest.mark.parametrize("stamp", [0.0, 0.04])
def test_the_numba_kernel_gives_numpys_bits(angular: tuple[float, float, float], stamp: float) -> None:
    # cloud/deskew_numba mirrors numpy's operations one by one (its docstring); the probe must find that here,
    # and then a fusion3d-like sweep (column runs of equal times, a few times in no order, -0.0 among them)
    # comes out the same to the bit, signs of zeros included, float32 in -> float32 out.
    pytest.importorskip("numba")
    from prism_loc.cloud import deskew_numba

    deskew_module = importlib.import_module("prism_loc.cloud.deskew")  # the package's `deskew` is the function

    assert deskew_numba.matches_numpy()  # numpy 2.4's einsum and OpenBLAS's FMA products on this machine
    rng = np.random.default_rng(5)
    times = np.repeat(np.linspace(-0.1, 0.0, 90), 12)[rng.permutation(1080)[:700]]
    times[:5] = [0.0, -0.0, 0.05, -0.1, 0.0]
    points = rng.normal(size=(len(times), 3)) * 15.0
    twist = ConstantTwist(np.array([2.0, -0.3, 0.1]), np.array(angular))
    for dtype in (np.float64, np.float32):
        fast = deskew(points.astype(dtype), times, twist, stamp)
        previous = deskew_module.use_numba(False)
        try:
            reference = deskew(points.astype(dtype), times, twist, stamp)
        finally:
            deskew_module.use_numba(previous)
        assert fast.dtype == reference.dtype == dtype
        assert np.array_equal(fast, reference) and np.array_equal(np.signbit(fast), np.signbit(reference))
    if any(angular):
        assert not np.array_equal(fast, points.astype(np.float32))  # it did move them

"""An optional numba kernel for `deskew.deskew` under a `ConstantTwist`: the same bits in two compiled passes.

numpy's version evaluates exp(t [v, w]) (`deskew.se3_exp`) at every distinct point time with ~30 array calls,
two of them stacks of (3, 3) products that numpy hands to BLAS one matrix at a time (twice per distinct time:
[phi]x^2 and the rotation relative to the stamp's), then gathers a (M, 3, 3) array to rotate the points; ~0.7 ms
for a 1,600-point sweep of 540 column times, once per scan in fusion3d (issue 22). Here every point's motion is
formed in registers from the same operands in the same order:

- the elementwise steps as numpy's ufuncs take them (each product and sum rounded on its own; numba does not
  contract them into FMAs without fastmath), the three squares of theta^2 summed left to right as `np.sum` over a
  length-3 axis does;
- sin, cos and safe^3 from numpy itself (`deskew_constant_twist` asks for them between the two passes), so libm
  or numpy's SIMD functions give their own bits;
- the (3, 3) matrix products as BLAS forms them, with `euler_numba._matmul`'s FMA chain or plain sums (whichever
  numpy's products give here, `euler_numba.products_match`), the einsums as plain sums from +0.0.

The motion depends only on a point's time, so evaluating it per point rather than per distinct time gives the
same numbers. `deskew_matches` probes the whole pipeline against numpy's once; `deskew.deskew` uses the kernel only
when it matches (tests/test_cloud_deskew.py checks both ways). numba is imported when this module is: import it
lazily.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.ndt.euler_numba import _fma, products_fused, same_bits


@njit(cache=True)
def _dot3(a0, a1, a2, b0, b1, b2, fused):
    """a . b over three terms as BLAS sums a (3, 3) product's entry: an FMA chain from +0.0, or plain sums."""
    if fused:
        return _fma(a2, b2, _fma(a1, b1, _fma(a0, b0, 0.0)))
    return ((0.0 + a0 * b0) + a1 * b1) + a2 * b2


@njit(cache=True)
def _einsum3(a0, a1, a2):
    """a0 + a1 + a2 as numpy's einsum sums a length-3 axis of products (numpy 2.4 here: the first, the third, then
    the second, onto its zeroed output)."""
    return ((0.0 + a0) + a2) + a1


@njit(cache=True)
def _motion(t, v, w, sin_s, cos_s, cube_s, fused, rot, trans):
    """rot (3, 3), trans (3,) = exp(t [v, w]) as `deskew.se3_exp` of one row computes them; sin_s, cos_s, cube_s
    are numpy's sin, cos and power 3 of this row's `safe` (`_safe_angles`)."""
    r0, r1, r2 = t * v[0], t * v[1], t * v[2]
    p0, p1, p2 = t * w[0], t * w[1], t * w[2]
    theta2 = (p0 * p0 + p1 * p1) + p2 * p2
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = 1.0 if small else theta
    sq = theta2 * theta2  # numpy's theta2**2: its square fast path, one product
    if small:
        a = (1.0 - theta2 / 6.0) + sq / 120.0
        b = (0.5 - theta2 / 24.0) + sq / 720.0
        c = (1.0 / 6.0 - theta2 / 120.0) + sq / 5040.0
    else:
        a = sin_s / safe
        b = (1.0 - cos_s) / (safe * safe)  # safe**2: numpy's square
        c = (safe - sin_s) / cube_s
    # k = [phi]x as deskew._skew fills it (zeros +0.0, the negated entries as numpy's unary minus)
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 2] = -p2, p1, -p0
    k[1, 0], k[2, 0], k[2, 1] = p2, -p1, p0
    v_mat = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            k2 = _dot3(k[i, 0], k[i, 1], k[i, 2], k[0, j], k[1, j], k[2, j], fused)  # k @ k, BLAS
            eye = 1.0 if i == j else 0.0
            rot[i, j] = (eye + a * k[i, j]) + b * k2
            v_mat[i, j] = (eye + b * k[i, j]) + c * k2
    for i in range(3):
        trans[i] = _einsum3(v_mat[i, 0] * r0, v_mat[i, 1] * r1, v_mat[i, 2] * r2)  # einsum("kij,kj->ki")


@njit(cache=True)
def safe_angles(times, stamp, w):
    """(M + 1,) `se3_exp`'s `safe` (theta, or 1 below 1e-4 rad) at stamp + times[m], then at the stamp itself."""
    n = times.shape[0]
    out = np.empty(n + 1)
    for m in range(n + 1):
        t = stamp + times[m] if m < n else stamp
        p0, p1, p2 = t * w[0], t * w[1], t * w[2]
        theta = np.sqrt((p0 * p0 + p1 * p1) + p2 * p2)
        out[m] = 1.0 if theta < 1e-4 else theta
    return out


@njit(cache=True)
def moved_points(points, times, stamp, v, w, sin_s, cos_s, cube_s, fused):
    """(M, 3) float64: `deskew.deskew(points, times, ConstantTwist(v, w), stamp)` before its cast to the output
    dtype; sin_s, cos_s, cube_s (M + 1,) numpy's sin, cos and power 3 of `safe_angles(times, stamp, w)`."""
    n = times.shape[0]
    r0 = np.empty((3, 3))
    p0 = np.empty(3)
    _motion(stamp, v, w, sin_s[n], cos_s[n], cube_s[n], fused, r0, p0)
    rot = np.empty((3, 3))
    trans = np.empty(3)
    rel = np.empty((3, 3))
    out = np.empty((n, 3))
    position = np.empty(3)
    last = np.nan
    for m in range(n):
        t = stamp + times[m]
        if t != last:  # a sweep's points come column by column: one motion per run of equal times
            last = t  # (times equal but for a zero's sign give the same motion: every zero is added to +0.0)
            _motion(t, v, w, sin_s[m], cos_s[m], cube_s[m], fused, rot, trans)
            for i in range(3):  # r0.T @ rot (BLAS, r0t's row i is r0's column i)
                for j in range(3):
                    rel[i, j] = _dot3(r0[0, i], r0[1, i], r0[2, i], rot[0, j], rot[1, j], rot[2, j], fused)
            d0, d1, d2 = trans[0] - p0[0], trans[1] - p0[1], trans[2] - p0[2]
            for i in range(3):
                position[i] = _dot3(d0, d1, d2, r0[0, i], r0[1, i], r0[2, i], fused)  # (t - p0) @ r0t.T, BLAS
        x, y, z = points[m, 0], points[m, 1], points[m, 2]
        for i in range(3):
            out[m, i] = _einsum3(rel[i, 0] * x, rel[i, 1] * y, rel[i, 2] * z) + position[i]  # einsum("mij,mj->mi")
    return out


def deskew_constant_twist(points, times, linear, angular, stamp: float) -> np.ndarray:  # noqa: ANN001 (arrays)
    """(M, 3) float64: `deskew.deskew(points, times, ConstantTwist(linear, angular), stamp)` before its cast (call
    `matches_numpy` first: it finds how BLAS forms products here)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    times = np.ascontiguousarray(times, dtype=np.float64)
    v, w = np.asarray(linear, dtype=np.float64), np.asarray(angular, dtype=np.float64)
    safe = safe_angles(times, stamp, w)
    return moved_points(points, times, stamp, v, w, np.sin(safe), np.cos(safe), safe**3, bool(products_fused()))


_MATCHES: list[bool] = []  # the probe's verdict, once


def matches_numpy(samples: int = 24) -> bool:
    """Whether this kernel gives `deskew.deskew`'s numpy bits (signs of zeros included) here, probed once on random
    sweeps: still and slow turns (the Taylor branch below 1e-4 rad), fast ones, runs of equal times, stamps 0 and
    not. False (numpy kept) when numpy's products match neither form or its einsum sums in another order."""
    if not _MATCHES:
        from prism_loc.cloud.deskew import ConstantTwist
        from prism_loc.cloud.deskew import moved_points as numpy_moved_points

        ok = products_fused() is not None
        rng = np.random.default_rng(0)
        for k in range(samples if ok else 0):
            n = int(rng.integers(1, 200))
            points, times = rng.normal(size=(n, 3)) * 10.0, rng.choice(np.linspace(-0.1, 0.1, 40), n)
            v, w = rng.normal(size=3) * 3.0, rng.normal(size=3) * (0.5 if k % 3 else 1e-5) * (k % 4 != 0)
            stamp = (0.0, 0.03, -0.02)[k % 3]
            expected = numpy_moved_points(points, times, ConstantTwist(v, w), stamp)
            ok = ok and same_bits(expected, deskew_constant_twist(points, times, v, w, stamp))
        _MATCHES.append(ok)
    return _MATCHES[0]

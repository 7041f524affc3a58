"""An optional numba kernel for `euler.rotation_derivatives`: R, dR and d2R of one pose in one call, the same bits.

NDT registration asks for the rotation's derivatives at every score evaluation (~7 a scan in fusion3d); numpy's
version builds nine elemental matrices and 19 small matrix products in Python, ~100 us a call, as long as the
kernel's score of a 1,000-point scan. Here the same products run in one compiled call (~5 us).

Bit for bit: numpy's (3, 3) @ (3, 3) goes to BLAS, which on this machine (OpenBLAS, Haswell kernels) forms each
entry as fma(a2, b2, fma(a1, b1, fma(a0, b0, 0))); without FMA it would round every product. `products_match(fused)` probes
numpy once for which of the two it does, and `euler_derivatives` mirrors that one with the same operands in the
same order (eye @ F0 @ F1 @ F2, left to right, as `euler.rotation_derivatives`). When numpy matches neither, the
registration keeps numpy's version (`registration._rotation_derivatives`). The cosines and sines come from numpy,
as in `euler._elemental_derivatives`. tests/test_ndt_registration.py checks that the two agree to the bit.
numba is imported when this module is: import it lazily.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def _fma(typingctx, a, b, c):
    """float64 a * b + c rounded once: LLVM's fma, as laser2d's float32 one (numba has none of its own)."""
    return types.float64(types.float64, types.float64, types.float64), lambda ctx, builder, sig, args: builder.fma(
        *args
    )


@njit(cache=True)
def _matmul(a, b, out, fused):
    """out = a @ b for (3, 3) float64, each entry summed over k = 0, 1, 2 from +0.0 as BLAS does (fused or not):
    a sum of -0.0 products is +0.0, as numpy's, so even the signs of zeros agree."""
    for i in range(3):
        for j in range(3):
            if fused:
                out[i, j] = _fma(a[i, 2], b[2, j], _fma(a[i, 1], b[1, j], _fma(a[i, 0], b[0, j], 0.0)))
            else:
                out[i, j] = ((0.0 + a[i, 0] * b[0, j]) + a[i, 1] * b[1, j]) + a[i, 2] * b[2, j]


@njit(cache=True)
def _elemental(axis, c, s, order, out):
    """`euler._elemental_derivatives`'s matrix of `order` (0, 1, 2) about `axis` from cos c and sin s."""
    if order == 0:
        cc, ss, one = c, s, 1.0
    elif order == 1:
        cc, ss, one = -s, c, 0.0
    else:
        cc, ss, one = -c, -s, 0.0
    i, j = (1, 2) if axis == 0 else ((2, 0) if axis == 1 else (0, 1))
    out[:, :] = 0.0
    out[axis, axis] = one
    out[i, i] = cc
    out[j, j] = cc
    out[i, j] = -ss
    out[j, i] = ss


@njit(cache=True)
def _product(factors, orders, cos, sin, fused, out):
    """eye @ F(factors[0]) @ F(factors[1]) @ F(factors[2]), each factor differentiated orders[axis] times."""
    left = np.eye(3)
    factor = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for n in range(3):
        ax = factors[n]
        _elemental(ax, cos[ax], sin[ax], orders[ax], factor)
        _matmul(left, factor, tmp, fused)
        left[:, :] = tmp
    out[:, :] = left


@njit(cache=True)
def euler_derivatives(factors, cos, sin, fused):
    """(R (3, 3), dR (3, 3, 3), d2R (3, 3, 3, 3)) as `euler.rotation_derivatives` returns them."""
    rot = np.empty((3, 3))
    d_r = np.empty((3, 3, 3))
    d2_r = np.empty((3, 3, 3, 3))
    orders = np.zeros(3, dtype=np.int64)
    tmp = np.empty((3, 3))
    for i in range(3):
        orders[:] = 0
        orders[i] = 1
        _product(factors, orders, cos, sin, fused, tmp)
        d_r[i] = tmp
        orders[i] = 2
        _product(factors, orders, cos, sin, fused, tmp)
        d2_r[i, i] = tmp
        for j in range(i):
            orders[:] = 0
            orders[i] = 1
            orders[j] = 1
            _product(factors, orders, cos, sin, fused, tmp)
            d2_r[i, j] = tmp
            d2_r[j, i] = tmp
    orders[:] = 0
    _product(factors, orders, cos, sin, fused, rot)
    return rot, d_r, d2_r


def products_match(fused: bool, samples: int = 64) -> bool:
    """Whether numpy's (3, 3) @ (3, 3) gives `_matmul`'s bits (fused or not), signs of zeros included, on random
    matrices with zeros of both signs among their entries (the elemental rotations' zeros and -sin 0)."""
    rng = np.random.default_rng(0)
    out = np.empty((3, 3))
    for _ in range(samples):
        a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        a[rng.random((3, 3)) < 0.3] = 0.0
        b[rng.random((3, 3)) < 0.3] = -0.0
        _matmul(a, b, out, fused)
        expected = a @ b
        if not (np.array_equal(expected, out) and np.array_equal(np.signbit(expected), np.signbit(out))):
            return False
    return True


_FUSED: list[bool | None] = []


def products_fused() -> bool | None:
    """True or False: numpy's (3, 3) products here are `_matmul`'s with `fused` so (probed once, as BLAS takes the
    same path for any small product: the cloud kernels mirror it too); None: neither, numpy's versions are kept."""
    if not _FUSED:
        _FUSED.append(True if products_match(True) else (False if products_match(False) else None))
    return _FUSED[0]


def same_bits(expected: np.ndarray, got: np.ndarray) -> bool:
    """Equal arrays, signs of zeros included (np.array_equal takes -0.0 == 0.0)."""
    return bool(np.array_equal(expected, got) and np.array_equal(np.signbit(expected), np.signbit(got)))

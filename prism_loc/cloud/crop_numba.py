"""An optional numba kernel for `preprocess.crop_and_mount`: the range crop and the sensor mount in one pass.

numpy takes a norm per point (`range_mask`), then gathers the kept points and multiplies them by the mount's
rotation through BLAS: ~0.7 ms for a 12,800-point sweep under load, once per scan in fusion3d (issue 22). Here
each point's range is the same sqrt((x^2 + y^2) + z^2) `np.linalg.norm` takes over a length-3 axis, and its
rotated coordinates the FMA chain (or the plain sums) BLAS forms each entry of a product with, as
`euler_numba.products_match` finds numpy's products here; `matches_numpy` probes the whole crop once, and
`preprocess.crop_and_mount` keeps numpy's version when it does not match (tests/test_cloud_preprocess.py).
numba is imported when this module is: import it lazily.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from prism_loc.ndt.euler_numba import _fma, products_fused, same_bits


@njit(cache=True)
def crop_mount(points, min_range, max_range, rotation, translation, fused):
    """(keep (K,) int64 ascending, (K, 3) float64 rotation @ p + translation) of the points with min_range <=
    |p| < max_range, as `preprocess.crop_and_mount` computes them with numpy."""
    n = points.shape[0]
    keep = np.empty(n, dtype=np.int64)
    out = np.empty((n, 3))
    k = 0
    for m in range(n):
        x, y, z = np.float64(points[m, 0]), np.float64(points[m, 1]), np.float64(points[m, 2])
        r = np.sqrt((x * x + y * y) + z * z)
        if not (r >= min_range and r < max_range):
            continue
        keep[k] = m
        for i in range(3):
            if fused:
                s = _fma(z, rotation[i, 2], _fma(y, rotation[i, 1], _fma(x, rotation[i, 0], 0.0)))
            else:
                s = ((0.0 + x * rotation[i, 0]) + y * rotation[i, 1]) + z * rotation[i, 2]
            out[k, i] = s + translation[i]
        k += 1
    return keep[:k].copy(), out[:k].copy()


def crop_and_mount(points, min_range: float, max_range: float, rotation, translation):  # noqa: ANN001, ANN201
    """`preprocess.crop_and_mount` by the kernel (call `matches_numpy` first: it finds how BLAS forms products)."""
    return crop_mount(points, float(min_range), float(max_range), np.ascontiguousarray(rotation, dtype=np.float64),
                      np.ascontiguousarray(translation, dtype=np.float64), bool(products_fused()))  # fmt: skip


_MATCHES: list[bool] = []  # the probe's verdict, once


def matches_numpy(samples: int = 8) -> bool:
    """Whether the kernel gives numpy's indices and bits here (signs of zeros included), probed once on random
    float32 and float64 clouds with points on both range bounds and zeros among their coordinates."""
    if not _MATCHES:
        from prism_loc.cloud.preprocess import numpy_crop_and_mount
        from prism_loc.geometry import quaternion_to_matrix

        ok = products_fused() is not None
        rng = np.random.default_rng(0)
        for k in range(samples if ok else 0):
            n = int(rng.integers(1, 300))
            points = (rng.normal(size=(n, 3)) * 20.0).astype(np.float32 if k % 2 else np.float64)
            points[: n // 4, 1:] = 0.0
            points[: n // 8, 0] = (1.0, 60.0)[k % 2]  # on a bound
            q = rng.normal(size=4)
            rotation, translation = quaternion_to_matrix(q / np.linalg.norm(q)), rng.normal(size=3)
            keep, moved = numpy_crop_and_mount(points, 1.0, 60.0, rotation, translation)
            got_keep, got = crop_and_mount(points, 1.0, 60.0, rotation, translation)
            ok = ok and np.array_equal(keep, got_keep) and same_bits(moved, got)
        _MATCHES.append(ok)
    return _MATCHES[0]

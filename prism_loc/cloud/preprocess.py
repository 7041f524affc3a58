"""Cloud preprocessing before registration: range and height crops, voxel downsampling, random subsampling.

Every function returns indices (or a mask) into its input rather than new points, so the caller keeps the
per-point times, intensities and rings aligned with one `points[idx], times[idx]`.

Voxel downsampling keeps, per voxel, the FIRST point in input order (the lowest index), as KISS-ICP does
(PRBonn/kiss-icp, cpp/kiss_icp/core/VoxelUtils.cpp), not the centroid as PCL's VoxelGrid does: the kept
point is a real measurement, so its time still says when it was taken (deskewing needs that; a centroid
mixes points taken up to a sweep apart) and its intensity and ring stay its own; and it is deterministic,
since it depends only on the input order. Voxels are the cells [i, i + 1) * leaf_size on each axis of the
cloud's frame. With numba, `voxel_numba` finds the first points in one pass (the same indices; `use_numba(False)`
forces numpy's `np.unique`, the reference).
"""

from __future__ import annotations

import numpy as np

from prism_loc.numba_switch import NumbaSwitch

_switch = NumbaSwitch("prism_loc.cloud.voxel_numba")
_crop_switch = NumbaSwitch("prism_loc.cloud.crop_numba")


def use_numba(enabled: bool) -> bool:
    """True: the first point per voxel by voxel_numba's one-pass kernel and the crop and mount by crop_numba's
    (the default); False: numpy's unique and products, the reference. Returns the previous setting."""
    _crop_switch.use(enabled)
    return _switch.use(enabled)


def range_mask(points: np.ndarray, min_range: float = 0.0, max_range: float = np.inf) -> np.ndarray:
    """(M,) True where min_range <= |p| < max_range (m), half-open like LaserScan.valid_mask."""
    r = np.linalg.norm(np.asarray(points, dtype=float), axis=1)
    return (r >= min_range) & (r < max_range)


def crop_and_mount(
    points: np.ndarray, min_range: float, max_range: float, rotation: np.ndarray, translation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(keep (K,) ascending indices of the points with min_range <= |p| < max_range (m), (K, 3) float64 those
    points moved by the mount: rotation (3, 3) @ p + translation (3,) m), as one numba pass where it gives numpy's
    bits (`crop_numba`)."""
    kernels = _crop_switch.kernels()
    if kernels is not None and kernels.matches_numpy():
        return kernels.crop_and_mount(np.ascontiguousarray(points), min_range, max_range, rotation, translation)
    return numpy_crop_and_mount(points, min_range, max_range, rotation, translation)


def numpy_crop_and_mount(
    points: np.ndarray, min_range: float, max_range: float, rotation: np.ndarray, translation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`crop_and_mount` by numpy, the reference."""
    xyz = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = np.flatnonzero(range_mask(xyz, min_range, max_range))
    return keep, xyz[keep] @ np.asarray(rotation, dtype=float).T + np.asarray(translation, dtype=float)


def height_mask(points: np.ndarray, z_min: float = -np.inf, z_max: float = np.inf) -> np.ndarray:
    """(M,) True where z_min <= z < z_max (m), z of the cloud's own frame (transform a tilted sensor first)."""
    z = np.asarray(points, dtype=float)[:, 2]
    return (z >= z_min) & (z < z_max)


def voxel_downsample(points: np.ndarray, leaf_size: float) -> np.ndarray:
    """(V,) ascending indices of the first point of each occupied voxel of side `leaf_size` (m)."""
    if not leaf_size > 0.0:
        raise ValueError(f"leaf_size must be > 0 m, not {leaf_size}")
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    kernels = _switch.kernels()
    if kernels is not None:
        first, ok = kernels.first_per_voxel(np.ascontiguousarray(points, dtype=np.float64), float(leaf_size))
        if ok:
            return first
    cells = np.floor(points / leaf_size)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1.0
    if float(np.prod(extent)) < 2.0**62:
        # One int64 key per cell: np.unique on a 1-D key is several times faster than on rows.
        c = cells.astype(np.int64)
        key = (c[:, 0] * int(extent[1]) + c[:, 1]) * int(extent[2]) + c[:, 2]
        _, first = np.unique(key, return_index=True)
    else:  # a cloud spanning more than 2^62 cells: rows of floats (exact integers up to 2^53)
        _, first = np.unique(cells, axis=0, return_index=True)
    return np.sort(first)  # np.unique gives the first occurrence of each cell; back to input order


def random_subsample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(min(n, k),) ascending indices of k of n points drawn without replacement; all n if k >= n."""
    if k < 0:
        raise ValueError(f"k must be >= 0, not {k}")
    if k >= n:
        return np.arange(n, dtype=np.int64)
    return np.sort(rng.choice(n, size=k, replace=False)).astype(np.int64)


def preprocess(
    points: np.ndarray,
    *,
    min_range: float = 0.0,
    max_range: float = np.inf,
    z_min: float | None = None,
    z_max: float | None = None,
    leaf_size: float | None = None,
    max_points: int | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(V,) ascending indices into points (M, 3) after, in order: the range crop, the height crop (when
    z_min or z_max is given), the voxel downsample (when leaf_size is given), at most `max_points` drawn
    with `rng` (required then). Voxels before the draw: the voxel grid evens the density, the draw caps the
    cost."""
    points = np.asarray(points)
    keep = range_mask(points, min_range, max_range)
    if z_min is not None or z_max is not None:
        keep &= height_mask(points, -np.inf if z_min is None else z_min, np.inf if z_max is None else z_max)
    idx = np.flatnonzero(keep)
    if leaf_size is not None:
        idx = idx[voxel_downsample(points[idx], leaf_size)]
    if max_points is not None:
        if rng is None:
            raise ValueError("max_points needs an explicit rng (np.random.Generator)")
        idx = idx[random_subsample(len(idx), max_points, rng)]
    return idx

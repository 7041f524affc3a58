"""6-DoF NDT registration: Newton's method on the point-to-distribution score (Magnusson 2009 ch. 6).

`register(ndt_map, source, initial)` maximises `score.score_derivatives`'s score of the source points over the
pose p = (x, y, z, roll, pitch, yaw) of source in target, as PCL's `NormalDistributionsTransform::
computeTransformation` does:

1. At p, the gradient g and Hessian H of the score (eqs. 6.12, 6.13). The Newton step solves H dp = -g
   (Magnusson 2009 alg. 2). Where H is not negative definite (far from the optimum) the step would climb down,
   so its eigenvalues are replaced by -max(|lambda|, 1e-9 max |lambda|): the same eigenvectors, all curvatures
   negative, an ascent direction always (Nocedal & Wright 2006 sec. 3.4, "modified Newton"). PCL solves with a
   JacobiSVD instead and flips the direction inside the line search when it is not an ascent.
2. A step length along dp / |dp| by More-Thuente's line search (`line_search.more_thuente`, as PCL's
   computeStepLengthMT), from |dp| within [min(transformation_epsilon / 2, |dp|), step_size]: PCL's bounds,
   so no step is longer than step_size (a norm over m and rad together, as in PCL), but a Newton step shorter
   than epsilon / 2 is not lengthened past the optimum as PCL does.
3. Converged when the step length falls below transformation_epsilon (PCL <= 1.11's test on delta_norm), or
   stopped after max_iterations (then `converged` is False). PCL 1.12+ tests the squared translation of the
   step against transformation_epsilon instead, which with step_size 0.1 and epsilon 0.01 holds after the first
   step (|dt|^2 <= 0.1^2): PCL 1.13 stops there (measured in benchmarks/README.md).

Defaults are PCL's: resolution 1.0 m (of the map, `DEFAULT_RESOLUTION`), step_size 0.1, outlier_ratio 0.55,
transformation_epsilon 0.01, max_iterations 35. The angles are ROS's "rpy" (R = Rz Ry Rx) by default, so the
covariance is in the project's order; convention="xyz" uses PCL's R = Rx Ry Rz.

With numba installed (optional, imported on first use), backend="auto" evaluates the score with the fused kernel
of `score_numba`; backend="numpy" uses `score.score_derivatives`, the reference it is tested against.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from prism_loc.ndt import line_search
from prism_loc.ndt.euler import as_pose_vector, factor_axes, pose_matrix, rotation_derivatives
from prism_loc.ndt.radius_score import RADIUS_NEIGHBOURS, radius_score_derivatives
from prism_loc.ndt.score import DEFAULT_OUTLIER_RATIO, NdtScore, gauss_constants, score_derivatives
from prism_loc.ndt.voxel_map import NdtVoxelMap
from prism_loc.params import param, validate

DEFAULT_RESOLUTION = 1.0  # m, PCL's NormalDistributionsTransform::resolution_
GROUP = "registration"
NEIGHBOURHOODS = (1, 7, RADIUS_NEIGHBOURS)


@dataclass(frozen=True)
class NdtRegistrationParams:
    """Newton's method settings; PCL's names beside ours."""

    step_size: float = param(0.1, low=1e-4, high=10.0, step=0.01, unit="m | rad", group=GROUP,
                             doc="longest step of the line search, a norm over x y z (m) and angles (rad); "
                             "PCL's step_size")  # fmt: skip
    transformation_epsilon: float = param(1e-2, low=1e-8, high=1.0, step=1e-3, unit="m | rad", group=GROUP,
                                          doc="converged when a step is shorter than this; PCL's "
                                          "transformation_epsilon")  # fmt: skip
    max_iterations: int = param(35, low=1, high=1000, step=1, group=GROUP,
                                doc="Newton iterations at most; PCL's maximum_iterations")  # fmt: skip
    outlier_ratio: float = param(DEFAULT_OUTLIER_RATIO, low=0.0, high=0.99, step=0.01, group=GROUP,
                                 doc="share of points taken as outliers in the score's mixture (Magnusson 2009 "
                                 "eq. 6.7); PCL's outlier_ratio")  # fmt: skip
    neighbours: int = param(RADIUS_NEIGHBOURS, low=1, high=27, step=1, group=GROUP,
                            doc="voxels each point is scored against: 27 = those of the 3 x 3 x 3 block around it "
                            "whose mean is within one resolution (PCL's radius search), 7 = its own and the 6 face "
                            "neighbours (ndt_omp DIRECT7), 1 = its own (DIRECT1, ~3x faster, a coarser "
                            "optimum)")  # fmt: skip
    line_search: str = param("more-thuente", choices=("more-thuente", "backtracking"), group=GROUP,
                             doc="step-length rule: More-Thuente 1994 as PCL, or Armijo backtracking")  # fmt: skip
    convention: str = param("rpy", choices=("rpy", "xyz"), group=GROUP,
                            doc="Euler angles optimised: rpy = ROS (Rz Ry Rx), xyz = PCL (Rx Ry Rz)")  # fmt: skip
    backend: str = param("auto", choices=("auto", "numpy", "numba"), group=GROUP,
                         doc="score kernel: numba when installed (auto), or the numpy reference")  # fmt: skip


@dataclass(frozen=True)
class Registration:
    """The result of `register`. Lengths in m, angles in rad."""

    transform: np.ndarray  # (4, 4) target <- source
    score: float  # eq. 6.10 at `transform`, larger is better (PCL's getFitnessScore is a different measure)
    iterations: int  # Newton steps taken
    converged: bool  # the last step was shorter than transformation_epsilon
    covariance: np.ndarray  # (6, 6) x y z roll pitch yaw (ROS order, "rpy" angles), see `pose_covariance`
    hessian: np.ndarray  # (6, 6) of the score at `transform`, w.r.t. the optimised convention's angles
    evaluations: int  # score evaluations, line-search trials included
    pairs: int  # (point, voxel) pairs at `transform`


def newton_direction(gradient: np.ndarray, hessian: np.ndarray) -> np.ndarray:
    """-H^-1 g with H made negative definite by its eigenvalues -> -max(|lambda|, 1e-9 max |lambda|)."""
    lam, vec = np.linalg.eigh(0.5 * (hessian + hessian.T))
    floor = 1e-9 * max(np.abs(lam).max(), 1e-300)
    lam = -np.maximum(np.abs(lam), floor)
    return -(vec / lam) @ (vec.T @ gradient)


def pose_covariance(hessian: np.ndarray, resolution: float, outlier_ratio: float = DEFAULT_OUTLIER_RATIO):
    """(6, 6) pose covariance from the score's Hessian: (-d1 d2) (-H)^-1 (a Laplace approximation).

    Scaling: near a match (q = x'^T Sigma^-1 x' small) a pair scores -d1 exp(-d2 q / 2) ~ -d1 + (d1 d2 / 2) q,
    so the score divided by -d1 d2 is, to second order, the Gaussian log-likelihood -q / 2 of the points under
    their voxels' distributions; the inverse of its negative Hessian is the Laplace (Cramer-Rao) covariance
    (J^T Sigma^-1 J)^-1 over the matched points, each weighted by exp(-d2 q / 2). The points are taken as
    independent, so it shrinks as 1 / points and is optimistic for correlated scan points; a degenerate
    direction (a corridor) shows as a large variance. A Hessian that is not negative definite is first made so
    as `newton_direction` does.
    """
    d1, d2 = gauss_constants(resolution, outlier_ratio)
    lam, vec = np.linalg.eigh(0.5 * (hessian + hessian.T))
    floor = 1e-9 * max(np.abs(lam).max(), 1e-300)
    information = np.maximum(-lam, floor) / (-d1 * d2)
    cov = (vec / information) @ vec.T
    return 0.5 * (cov + cov.T)


# The kernel's tables of each map, per neighbourhood, built on a map's first registration and kept while the map
# lives: on a 200 m x 200 m map (79,000 voxels at 1 m) they take 12 / 61 / 225 ms to build for 1 / 7 / 27
# neighbours, once per scan in fusion3d without this (benchmarks/ndt_kernel_tables.py). A map is immutable.
_KERNELS: weakref.WeakKeyDictionary[NdtVoxelMap, dict[int, Any]] = weakref.WeakKeyDictionary()


def _fused_score(ndt_map: NdtVoxelMap, neighbours: int, kernel_class: type) -> Any:
    tables = _KERNELS.setdefault(ndt_map, {})
    if neighbours not in tables:
        tables[neighbours] = kernel_class(ndt_map, neighbours)
    return tables[neighbours]


class _Objective:
    """The score and its derivatives at pose vectors, by the numpy reference or the numba kernel."""

    def __init__(self, ndt_map: NdtVoxelMap, points: np.ndarray, params: NdtRegistrationParams) -> None:
        self.map, self.params = ndt_map, params
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.d1, self.d2 = gauss_constants(ndt_map.resolution, params.outlier_ratio)
        self.kernel = None
        if params.backend != "numpy":
            try:
                from prism_loc.ndt.score_numba import FusedScore
            except ImportError:
                if params.backend == "numba":
                    raise ValueError("backend 'numba' needs the numba package (pip install numba)") from None
            else:
                self.kernel = _fused_score(ndt_map, params.neighbours, FusedScore)
        self.evaluations = 0

    def __call__(self, pose: np.ndarray, order: int, convention: str | None = None) -> NdtScore:
        self.evaluations += 1
        convention = convention or self.params.convention
        if self.kernel is None and self.params.neighbours == RADIUS_NEIGHBOURS:
            return radius_score_derivatives(self.map, self.points, pose, None, self.params.outlier_ratio, convention,
                                            order)  # fmt: skip
        if self.kernel is None:
            return score_derivatives(self.map, self.points, pose, self.params.outlier_ratio, self.params.neighbours,
                                     convention, order)  # fmt: skip
        rot, d_rot, d2_rot = _rotation_derivatives(pose[3:], convention)
        value, grad, hess, pairs = self.kernel(self.points, rot, pose[:3].copy(), d_rot, d2_rot, self.d1, self.d2,
                                               order)  # fmt: skip
        return NdtScore(value, grad, hess if order >= 2 else None, pairs)


_COMPILED_DERIVATIVES: list = []  # [fused] once probed: euler_numba mirrors numpy's products; [None]: it does not


def _rotation_derivatives(angles: np.ndarray, convention: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`euler.rotation_derivatives`, by `euler_numba` when it gives numpy's bits here (probed once), ~20x faster.
    Only the numba score kernel's path calls it, so numba is there."""
    if not _COMPILED_DERIVATIVES:
        from prism_loc.ndt import euler_numba

        fused = True if euler_numba.products_match(True) else (False if euler_numba.products_match(False) else None)
        _COMPILED_DERIVATIVES.append(fused)
    fused = _COMPILED_DERIVATIVES[0]
    if fused is None:
        return rotation_derivatives(angles, convention)
    from prism_loc.ndt.euler_numba import euler_derivatives

    # the cosines and sines as euler._elemental_derivatives takes them: numpy's, one 0-d angle at a time
    a0, a1, a2 = (np.asarray(a, dtype=float) for a in angles)
    cos = np.array([np.cos(a0), np.cos(a1), np.cos(a2)])
    sin = np.array([np.sin(a0), np.sin(a1), np.sin(a2)])
    axes = _FACTOR_AXES.get(convention)
    if axes is None:
        axes = _FACTOR_AXES[convention] = np.array(factor_axes(convention), dtype=np.int64)
    return euler_derivatives(axes, cos, sin, fused)


_FACTOR_AXES: dict[str, np.ndarray] = {}  # convention -> its factors' axes, as euler_derivatives takes them


def warm_up(ndt_map: NdtVoxelMap, params: NdtRegistrationParams | None = None) -> None:
    """Build the map's hash and load (or compile) the numba kernel now, so a timed `register` measures alignment
    only, as PCL's setInputTarget builds its search structure before align() is timed."""
    objective = _Objective(ndt_map, np.zeros((1, 3)), params or NdtRegistrationParams())
    objective(np.zeros(6), order=2)


_VALID_PARAMS: set[NdtRegistrationParams] = set()  # settings that passed `validate` (frozen: equal ones pass alike)


def register(
    ndt_map: NdtVoxelMap,
    source: np.ndarray,
    initial: np.ndarray | None = None,
    params: NdtRegistrationParams | None = None,
) -> Registration:
    """Align (M, 3) source points (m, source frame) to the map from `initial`, a (4, 4) target <- source
    transform or a (6,) pose in `params.convention` (identity when None)."""
    params = params or NdtRegistrationParams()
    if params not in _VALID_PARAMS:  # validate() builds the spec anew: 1.6 % of fusion3d's replay at every scan
        validate(params, "NDT registration")
        if len(_VALID_PARAMS) > 1024:
            _VALID_PARAMS.clear()
        _VALID_PARAMS.add(params)
    if params.neighbours not in NEIGHBOURHOODS:
        raise ValueError(f"neighbours must be one of {NEIGHBOURHOODS}, got {params.neighbours}")
    source = np.asarray(source, dtype=np.float64)
    if source.ndim != 2 or source.shape[1] != 3 or len(source) == 0:
        raise ValueError(f"source must be (M, 3) with M > 0, got {source.shape}")
    if not np.isfinite(source).all():
        raise ValueError("source points must be finite")
    objective = _Objective(ndt_map, source, params)
    pose = as_pose_vector(np.eye(4) if initial is None else initial, params.convention).copy()
    current = objective(pose, order=2)
    search = line_search.more_thuente if params.line_search == "more-thuente" else line_search.backtracking
    iterations, converged = 0, False
    while iterations < params.max_iterations:
        step = newton_direction(current.gradient, current.hessian)
        norm = float(np.linalg.norm(step))
        if not norm > 0 or not np.isfinite(norm):  # a zero gradient: nothing to improve (PCL: converged)
            converged = norm == 0
            break
        direction = step / norm
        trial: dict[str, NdtScore] = {}

        def phi(a: float, pose=pose, direction=direction, trial=trial) -> tuple[float, float]:
            # phi(a) = -score(p + a d): the line search minimises; its derivative is -grad . d
            # as PCL: the Hessian with the first trial (usually accepted), the gradient alone with the others
            trial["score"] = s = objective(pose + a * direction, order=1 if trial else 2)
            return -s.value, -float(s.gradient @ direction)

        # PCL's bounds [transformation_epsilon / 2, step_size], except that a Newton step shorter than the lower
        # bound is its own lower bound: PCL would lengthen it to epsilon / 2, past the optimum (measured on the
        # synthetic room: 0.08 deg off after 10 wasted trials, instead of 0.002 deg)
        alpha, _ = search(phi, -current.value, -float(current.gradient @ direction), norm,
                          min(params.transformation_epsilon / 2, norm), params.step_size)  # fmt: skip
        pose = pose + alpha * direction  # the line search's last trial is at alpha
        current = trial["score"]
        if current.hessian is None:
            current = objective(pose, order=2)
        iterations += 1
        if alpha < params.transformation_epsilon:  # PCL: delta_norm < transformation_epsilon_
            converged = True
            break
    hessian = current.hessian
    rpy_hessian = hessian if params.convention == "rpy" else objective(pose, 2, "rpy").hessian
    return Registration(
        transform=pose_matrix(pose, params.convention),
        score=current.value,
        iterations=iterations,
        converged=converged,
        covariance=pose_covariance(rpy_hessian, ndt_map.resolution, params.outlier_ratio),
        hessian=hessian,
        evaluations=objective.evaluations,
        pairs=current.pairs,
    )

"""NDT registration as a 6-DoF pose measurement of base_link for the ESKF, and the NDT yaw sweep of the start.

One cloud (`prepare_scan`): crop by range in the sensor frame -> into base_link by the mount (TF base_link <- sensor)
-> downsample (first point per voxel, `ndt_scan_leaf_size`) -> at most `ndt_scan_points` by a seeded draw ->
deskew (prism_loc.cloud.deskew): each point, taken at stamp + time, re-expressed in base_link at the filter's time
with the IMU-propagated motion held constant over the sweep (`ConstantTwist` of base_link's velocity and rate).
Deskewing to the filter's time rather than the cloud's stamp makes the registered pose the filter's own instant,
whatever the IMU sample phase: the offset `lead` = stamp - filter time is added to every point time.

`NdtCorrector.register` aligns the points to the map from the predicted base_link pose (prism_loc.ndt.registration:
Newton's method, PCL's defaults) and turns the result into what `measurements.pose_measurement` takes:
- the pose, and its covariance over position and the *local* rotation vector: the registration gives it over
  roll, pitch, yaw (R = Rz Ry Rx); a small change d(rpy) rotates the frame by the body rate omega = E d(rpy),
  E = [[1, 0, -sin p], [0, cos r, sin r cos p], [0, -sin r, cos r cos p]] (the ZYX Euler kinematics, e.g.
  Diebel 2006 eq. 2.7.3's inverse), so Sigma_theta = E Sigma_rpy E^T;
- scaled by N / `ndt_independent_points`: the Laplace covariance of `registration.pose_covariance` takes the N
  points as independent and shrinks as 1 / N, which neighbouring points of one scan (and a map's own errors) are not;
- plus the deskew's term (`deskew_covariance`): the twist the sweep was deskewed with is itself uncertain (the
  filter's velocity, attitude and gyro bias, and one gyro sample's noise), and its error moves the registration by
  the points' mean time after the filter's times it; on the 3D matrix it was most of the registrations' roll and
  pitch error, which the Hessian does not see (the parameter's doc, docs/backends.md);
- refused (with the reason) when it did not converge or its score per point is below `ndt_min_score` x (-d1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.cloud import ConstantTwist, deskew, random_subsample, voxel_downsample
from prism_loc.cloud.preprocess import crop_and_mount
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.geometry import quaternion_to_matrix
from prism_loc.messages import PointCloud
from prism_loc.ndt import NdtVoxelMap, gauss_constants, pose_matrix
from prism_loc.ndt.registration import NdtRegistrationParams, Registration, register
from prism_loc.ndt.score import point_values

MIN_SCAN_POINTS = 30  # fewer points after preprocessing: no registration (six unknowns, a meaningless Hessian)


@dataclass(frozen=True)
class ScanSettings:
    min_range: float  # m
    max_range: float  # m
    leaf_size: float  # m
    max_points: int
    deskew: bool

    @classmethod
    def of(cls, p: Fusion3dParams) -> ScanSettings:
        return cls(p.ndt_min_range, p.ndt_max_range, p.ndt_scan_leaf_size, p.ndt_scan_points, p.ndt_deskew)


@dataclass
class NdtCorrection:
    """One registration made into a measurement of base_link in the map, or refused."""

    registration: Registration
    position: np.ndarray  # (3,) m
    orientation: np.ndarray  # (4,) x y z w
    covariance: np.ndarray  # (6, 6) position m^2, local rotation vector rad^2
    score_per_point: float  # score / N / (-d1)
    refusal: str = ""  # why it is not fused; "" when usable


def prepare_scan(
    cloud: PointCloud,
    mount: tuple[np.ndarray, np.ndarray],
    settings: ScanSettings,
    rng: np.random.Generator,
    twist: tuple[np.ndarray, np.ndarray] | None,
    lead: float = 0.0,
) -> np.ndarray:
    """(K, 3) float64 points in base_link at the filter's time (see the module docstring). mount: (t (3,), q (4,))
    of the sensor in base_link; twist: (v (3,) m/s, w (3,) rad/s) of base_link in base_link, None: not deskewed;
    lead: cloud stamp - filter time (s)."""
    xyz = np.asarray(cloud.xyz).reshape(-1, 3)
    if xyz.dtype not in (np.float32, np.float64):
        xyz = xyz.astype(np.float64)
    rotation = quaternion_to_matrix(np.asarray(mount[1], dtype=float))
    keep, base = crop_and_mount(xyz, settings.min_range, settings.max_range, rotation, mount[0])
    # preprocess() without its range crop: every point here passed range_mask above, so it is finite (the crop
    # would keep all of them, at a norm of every point)
    idx = voxel_downsample(base, settings.leaf_size)
    idx = idx[random_subsample(len(idx), settings.max_points, rng)]
    points = base[idx]
    if twist is None or not settings.deskew or len(points) == 0:
        return points
    times = np.full(len(points), lead) if cloud.time is None else np.asarray(cloud.time, dtype=float)[keep][idx] + lead
    # T(t) = exp(t [v, w]) of base_link from the filter's time (t = 0): p_0 = T(t_i) p_i
    return deskew(points, times, ConstantTwist(twist[0], twist[1]), 0.0)


def sweep_time(cloud: PointCloud, lead: float) -> float:
    """s: the mean time of the sweep's points after the filter's time (`prepare_scan`'s lead + time)."""
    return lead + (0.0 if cloud.time is None or len(cloud.time) == 0 else float(np.mean(cloud.time)))


def deskew_covariance(twist_covariance: np.ndarray, mean_time: float) -> np.ndarray:
    """(6, 6) over base_link's position and local rotation vector (base_link axes) that the deskew's twist error
    puts in a registration: a twist off by dxi moves a point at time t by t dxi, and the registration of the whole
    sweep takes up the mean move, mean_time dxi, to first order (a rigid motion of the cloud). twist_covariance:
    (6, 6) of base_link's (v, w) in base_link (`output.base_twist`: the filter's velocity, attitude and gyro bias,
    and one gyro sample's white noise); mean_time: s (`sweep_time`)."""
    return mean_time**2 * np.asarray(twist_covariance, dtype=float)


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """(3, 3) E with omega_body = E d(roll, pitch, yaw) for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def local_covariance(rpy: np.ndarray, covariance_rpy: np.ndarray) -> np.ndarray:
    """(6, 6) over position and the local rotation vector from one over position and roll, pitch, yaw."""
    j = np.eye(6)
    j[3:, 3:] = euler_rate_matrix(float(rpy[0]), float(rpy[1]))
    cov = j @ np.asarray(covariance_rpy, dtype=float) @ j.T
    return 0.5 * (cov + cov.T)


def rpy_of(rotation: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw of R = Rz Ry Rx (3, 3)."""
    return np.array(
        [
            np.arctan2(rotation[2, 1], rotation[2, 2]),
            np.arcsin(np.clip(-rotation[2, 0], -1.0, 1.0)),
            np.arctan2(rotation[1, 0], rotation[0, 0]),
        ]
    )


class NdtCorrector:
    """The map's NDT voxels (built once) and the registration of prepared scans against them."""

    def __init__(
        self,
        map_points: np.ndarray,
        resolution: float,
        max_iterations: int,
        min_score: float,
        independent_points: float,
        neighbours: int = 7,
    ) -> None:
        self.ndt_map = NdtVoxelMap.build(np.asarray(map_points, dtype=np.float64).reshape(-1, 3), resolution)
        self.configure(max_iterations, min_score, independent_points, neighbours)
        self.d1, self.d2 = gauss_constants(resolution, self.settings.outlier_ratio)

    def configure(
        self, max_iterations: int, min_score: float, independent_points: float, neighbours: int, epsilon: float = 1e-3
    ) -> None:
        """The settings that need no new voxel map."""
        self.settings = NdtRegistrationParams(
            max_iterations=max_iterations, neighbours=neighbours, transformation_epsilon=epsilon
        )
        self.min_score = float(min_score)
        self.independent_points = float(independent_points)

    @property
    def resolution(self) -> float:
        return self.ndt_map.resolution

    def register(self, points: np.ndarray, predicted: np.ndarray, deskew: np.ndarray | None = None) -> NdtCorrection:
        """Align base_link points (K, 3) from the predicted map <- base_link (4, 4); `deskew` (6, 6): the
        covariance the deskew's twist noise adds (`deskew_covariance`, base_link axes), None: not deskewed."""
        # A start far from every voxel (a wrong datum put it 4,800 km off) gives a zero Hessian whose eigen-solve
        # overflows: refused below as non-finite, without numpy's RuntimeWarnings on the user's terminal.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            reg = register(self.ndt_map, points, predicted, self.settings)
            per_point = float(reg.score) / max(len(points), 1) / (-self.d1)
            rotation = reg.transform[:3, :3]
            rpy = rpy_of(rotation)
            covariance = local_covariance(rpy, reg.covariance) * (len(points) / self.independent_points)
            if deskew is not None:
                j = np.eye(6)
                j[:3, :3] = rotation  # position in the map, the rotation vector local (base_link's axes) already
                covariance = covariance + j @ deskew @ j.T
        refusal = ""
        if not (np.all(np.isfinite(reg.transform)) and np.all(np.isfinite(covariance))):
            refusal = "non-finite pose or covariance (no map voxel near the predicted pose)"
        elif not reg.converged:
            refusal = f"did not converge in {reg.iterations} iterations (ndt_max_iterations)"
        elif per_point < self.min_score:
            refusal = f"score per point {per_point:.3f} below ndt_min_score {self.min_score:g}"
        return NdtCorrection(reg, reg.transform[:3, 3].copy(), _quaternion(rotation), covariance, per_point, refusal)

    def point_values(self, transform: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K,) in [0, 1]: each point's term of the score (eq. 6.9) in its own voxel over the best (-d1), so 1 at a
        voxel's mean and 0 outside every voxel; for drawing."""
        return point_values(self.ndt_map, points @ transform[:3, :3].T + transform[:3, 3], self.d2)

    def yaw_sweep(
        self, points: np.ndarray, position: np.ndarray, roll: float, pitch: float, count: int
    ) -> tuple[float, NdtCorrection] | None:
        """The yaw (rad) of the best-scoring usable registration started at `count` yaws evenly spread over the
        circle at (position, roll, pitch), with that registration; None when none is usable."""
        best: tuple[float, NdtCorrection] | None = None
        for yaw in np.arange(count) * (2.0 * np.pi / count) - np.pi:
            start = pose_matrix(np.array([*position, roll, pitch, yaw]))
            found = self.register(points, start)
            if found.refusal:
                continue
            if best is None or found.registration.score > best[1].registration.score:
                best = (float(rpy_of(found.registration.transform[:3, :3])[2]), found)
        return best


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """(4,) x y z w of a rotation matrix (Shepperd's method through the largest diagonal term)."""
    m = rotation
    trace = np.trace(m)
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q = q / np.linalg.norm(q)
    return q if q[3] >= 0.0 else -q


def corrector_for(
    current: NdtCorrector | None, map_points: np.ndarray | None, params: Fusion3dParams
) -> NdtCorrector | None:
    """fusion3d's NDT corrector under `params`: `current` reconfigured, or the voxel map built anew when there is none
    yet or ndt_resolution changed (it is built once otherwise); None without a map."""
    if map_points is None:
        return None
    if current is None or current.resolution != params.ndt_resolution:
        current = NdtCorrector(map_points, params.ndt_resolution, params.ndt_max_iterations, params.ndt_min_score,
                               params.ndt_independent_points, params.ndt_neighbours)  # fmt: skip
    current.configure(params.ndt_max_iterations, params.ndt_min_score, params.ndt_independent_points,
                      params.ndt_neighbours, params.ndt_transformation_epsilon)  # fmt: skip
    return current

"""Laser2dLocalizer: nav2_amcl's filter loop (amcl_node.cpp, laserReceived) as a `prism_loc.backend.Estimator`.

One scan update, as beluga composes it (beluga/algorithm/amcl_core.hpp), from the shared stages of
`prism_loc.mcl` and laser2d's own sensor models:
  gate on odometry motion -> propagate (motion model) -> reweight (sensor model) -> update the recovery averages
  -> resample every resample_interval updates (low-variance + KLD + random injection) -> estimate (heaviest
  cluster) -> map -> odom = estimate (-) odom pose.
The first scan after an initial pose always updates, without motion, as nav2 does (its pf_init_ flag).
Without an initial pose, global relocalization (relocalize.py) takes the scans until it commits to a pose;
the filter is then seeded there and tracks from that scan on. The beams and the status after an update come from
scan_input.py, propagate / reweight / recovery from update.py, the state from filter_state.py; this file is the
flow: which input goes where, and when.
"""

from __future__ import annotations

import copy
import time
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.errors import UserError
from prism_loc.geometry import compose, transform_points
from prism_loc.laser2d.filter_state import Laser2dFilter, new_counters
from prism_loc.laser2d.map_checks import pose_problem
from prism_loc.laser2d.models import make_sensor_model
from prism_loc.laser2d.params import NAV2_IGNORED_KEYS, SENSOR_FIELDS, Laser2dParams
from prism_loc.laser2d.relocalize import LaserRelocalization
from prism_loc.laser2d.scan import laser_mount
from prism_loc.laser2d.scan_input import raw_scan, scan_beams, update_diagnosis
from prism_loc.laser2d.update import measurement_update
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.mcl.clustering import cluster_particles
from prism_loc.mcl.filter import WAITING_MESSAGE, converged, map_to_odom, resample, restart, update_due
from prism_loc.mcl.frames import OdometryTf
from prism_loc.mcl.motion import make_motion_model
from prism_loc.mcl.recovery import FreeSpaceSampler
from prism_loc.mcl.seeding import (
    finite_pose,
    gaussian_particles,
    initial_covariance,
    initial_pose,
    planar_covariance,
)
from prism_loc.messages import LaserScan, Odometry, PointCloud, Transform
from prism_loc.tf_buffer import TfBuffer, TransformError


class Laser2dLocalizer:
    """Likelihood-field KLD-MCL with nav2_amcl parity; see the module docstring for one update."""

    name: ClassVar[str] = "laser2d"
    Params: ClassVar[type] = Laser2dParams
    map_kind: ClassVar[str] = "occupancy_grid"  # the session loads a Nav2 map.yaml / image for it
    inputs: ClassVar[tuple[str, ...]] = ("scan",)
    capabilities: ClassVar[frozenset[str]] = frozenset({"particles", "global_localization", "nav2_params"})
    nav2_node: ClassVar[str] = "amcl"  # the node whose `ros__parameters` a nav2 params file holds for us
    nav2_ignored_keys: ClassVar[frozenset[str]] = NAV2_IGNORED_KEYS

    def __init__(self, params: Laser2dParams, grid: OccupancyGrid, seed: int = 0) -> None:
        if not isinstance(params, Laser2dParams):
            raise UserError(f"laser2d: expected Laser2dParams, got {type(params).__name__}")
        self.grid = grid
        self.params = params
        self.rng = np.random.default_rng(seed)
        self._frames = OdometryTf()
        self._free_space = FreeSpaceSampler(grid, params.freespace_downsampling)
        self._motion = make_motion_model(params)
        self._sensor = make_sensor_model(params, grid)
        self._reloc = LaserRelocalization(params, grid)
        self._f = Laser2dFilter()
        self._f.counters = new_counters()
        if params.set_initial_pose:
            why = "initial pose (parameters initial_pose.x/y/yaw)"
            self._seed(None, initial_pose(params), initial_covariance(params), why)

    # -- inputs -------------------------------------------------------------------------------------------

    def set_params(self, params: Laser2dParams) -> None:
        """Takes effect at the next update; the sensor model (and its distance map) is rebuilt only when needed."""
        if not isinstance(params, Laser2dParams):
            raise UserError(f"laser2d: expected Laser2dParams, got {type(params).__name__}")
        if any(getattr(params, name) != getattr(self.params, name) for name in SENSOR_FIELDS):
            self._sensor = make_sensor_model(params, self.grid)
        if params.freespace_downsampling != self.params.freespace_downsampling:
            self._free_space = FreeSpaceSampler(self.grid, params.freespace_downsampling)
        self._motion = make_motion_model(params)
        self._reloc.set_params(params)
        self.params = params

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """Re-seed max_particles from N(pose, covariance) (nav2 handleInitialPose + pf_init); the next scan updates.

        A running global relocalization is cancelled: the user's pose wins.
        """
        self._reloc.cancel()
        self._seed(stamp, pose, covariance, "initial pose")

    def seed_from_hypotheses(self, poses: np.ndarray, covariance: np.ndarray, stamp: float | None = None) -> None:
        """Re-seed max_particles split evenly over K hypotheses (K, 3), each N(pose_k, covariance (3,3) or (K,3,3)).

        Like an initial pose, it cancels a running global relocalization.
        """
        self._reloc.cancel()
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        covs = np.asarray(covariance, dtype=float)
        covs = np.broadcast_to(covs, (len(poses), 3, 3)) if covs.ndim == 2 else covs
        counts = np.diff(np.linspace(0, self.params.max_particles, len(poses) + 1).astype(int))
        particles = np.concatenate(
            [gaussian_particles(p, c, n, self.rng) for p, c, n in zip(poses, covs, counts, strict=True)]
        )
        self._reinitialise(particles, stamp, f"seeded from {len(poses)} hypotheses")

    def start_global_localization(self, stamp: float | None = None, uniform: bool = False) -> None:
        """Find the robot on the whole map from the next scan on (branch-and-bound search, then verification).

        The filter stops until the search commits (see relocalize.py). `uniform=True` is plain MCL instead:
        particles uniform over the free space (nav2's global_localization service, pf_init_model).
        """
        if uniform:
            self._reloc.cancel()
            self._reinitialise(self._free_space(self.params.max_particles, self.rng), stamp, "global localization")
            return
        self._reloc.start(float("nan") if stamp is None else float(stamp))
        self._f = Laser2dFilter(counters=self._f.counters, stamp=stamp, message="relocalization searching")

    @property
    def tf(self) -> TfBuffer:
        return self._frames.buffer

    def add_transform(self, transform: Transform, static: bool) -> None:
        self._frames.add_transform(transform, static)

    def add_odometry(self, odometry: Odometry) -> None:
        """Odometry becomes the odom -> child transform, unless /tf already carries that edge."""
        self._frames.add_odometry(odometry)

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        return None  # a 2D backend: clouds are for the 3D ones

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        f, p, c = self._f, self.params, self._f.counters
        c["scans_received"] += 1
        c["last_scan_stamp"] = float(scan.stamp)
        if f.particles is None and p.global_localization_at_start and not self._reloc.ever_started:
            self.start_global_localization(float(scan.stamp))
            f = self._f
        if f.particles is None and not self._reloc.active:
            f.level, f.message = "OK", WAITING_MESSAGE
            f.raw_scan = raw_scan(self.tf, p, self._base_frame()[0], scan)
            return None
        try:
            base, warning = self._base_frame()
            odom_pose = self.tf.lookup_pose2d(p.odom_frame_id, base, scan.stamp, p.transform_tolerance)
            laser_pose, mirrored = self._laser_pose(base, scan.frame_id, scan.stamp)
        except TransformError as exc:
            c["tf_failures"] += 1
            c["last_tf_failure_stamp"] = float(scan.stamp)  # the diagnostics: is the last scan's TF failing?
            f.level, f.message = "WARN", f"scan at {scan.stamp:.3f} s skipped: {exc}"
            return None
        if self._reloc.active:
            if not self._relocalize(scan, base, odom_pose, laser_pose, mirrored):
                return None
            f = self._f  # committed: seeded at the committed pose, and this scan is its first update
        first = f.pf_odom_pose is None
        if not update_due(f, odom_pose, p.update_min_d, p.update_min_a):
            c["gated_scans"] += 1
            return None
        keep_max = p.laser_model_type == "beam"
        beams = scan_beams(self.tf, p, scan, p.max_beams, keep_max, base, laser_pose, mirrored, odom_pose)
        if len(beams.ranges) < 2:
            c["empty_scans"] += 1
            f.level, f.message = "WARN", f"scan at {scan.stamp:.3f} s has {len(beams.ranges)} valid returns: no update"
            return None

        start = time.perf_counter()
        ess = measurement_update(f, p, self._motion, self._sensor, laser_pose, beams, odom_pose, first, self.rng)
        bins = self._resample() if f.resample_every(p.resample_interval) else None
        f.pf_odom_pose = odom_pose
        f.force_update = False
        update_ms = (time.perf_counter() - start) * 1e3

        clusters = cluster_particles(f.particles, f.weights, bins)
        f.pose, f.covariance = clusters.means[0], clusters.covariances[0]
        f.map_to_odom = map_to_odom(f.pose, odom_pose)
        f.scan_points = transform_points(compose(f.pose, laser_pose), beams.points())
        f.stamp = float(scan.stamp)
        f.level, f.message = update_diagnosis(f, self.grid, scan, warning)
        c.update(
            ess=ess,
            update_ms=update_ms,
            clusters=clusters.count,
            beams_used=len(beams.ranges),
            invalid_returns=beams.skipped_invalid,
            last_update_stamp=float(scan.stamp),
        )
        c["updates"] += 1
        return UpdateResult(float(scan.stamp), f.pose.copy(), f.covariance.copy(), len(f.particles), ess, update_ms)

    # -- snapshots and state ------------------------------------------------------------------------------

    def snapshot(self) -> Any:
        return copy.deepcopy(
            {
                "filter": self._f,
                "rng": self.rng.bit_generator.state,
                "frames": self._frames,
                "params": self.params,
                "relocalization": self._reloc.snapshot(),
            }
        )

    def restore(self, snapshot: Any) -> None:
        s = copy.deepcopy(snapshot)
        self.set_params(s["params"])
        self._f = s["filter"]
        self.rng.bit_generator.state = s["rng"]
        self._frames = s["frames"]
        self._reloc.restore(s["relocalization"])

    def measurement_field(self) -> np.ndarray | None:
        """(H, W) float32 in [0, 1], aligned with the grid: the hit likelihood of a beam endpoint in each cell
        under the current sensor parameters; the same array until they change. None for the beam model."""
        hit_field = getattr(self._sensor, "hit_field", None)
        return None if hit_field is None else hit_field()

    def map_to_odom(self) -> np.ndarray | None:
        """`state().map_to_odom` without copying the particles (the session asks after every update)."""
        return None if self._f.map_to_odom is None else self._f.map_to_odom.copy()

    def state(self) -> EstimatorState:
        f, c = self._f, self._f.counters
        cov = f.covariance
        diagnostics = dict(c)
        diagnostics["particle_count"] = 0 if f.particles is None else len(f.particles)
        diagnostics["cov_trace_xy"] = float("nan") if cov is None else float(cov[0, 0] + cov[1, 1])
        diagnostics["yaw_var"] = float("nan") if cov is None else float(cov[2, 2])
        diagnostics["w_slow"], diagnostics["w_fast"] = f.recovery.w_slow, f.recovery.w_fast
        diagnostics["tf_rejected"] = self.tf.rejected  # non-finite transforms kept out of the buffer
        state = EstimatorState(
            stamp=f.stamp,
            initialized=f.particles is not None,
            pose=None if f.pose is None else f.pose.copy(),
            covariance=None if cov is None else cov.copy(),
            map_to_odom=None if f.map_to_odom is None else f.map_to_odom.copy(),
            particles=None if f.particles is None else f.particles.copy(),
            weights=None if f.weights is None else f.weights.copy(),
            scan_points=None if f.scan_points is None else f.scan_points.copy(),
            drawables={} if f.raw_scan is None else {"raw_scan": {"points": f.raw_scan.copy()}},
            level=f.level,
            message=f.message,
            diagnostics=diagnostics,
        )
        self._reloc.fill_state(state)  # candidates, scores, posteriors, status; reloc_* diagnostics
        return state

    # -- internals ----------------------------------------------------------------------------------------

    def _seed(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray, why: str) -> None:
        pose = finite_pose(pose, f"laser2d {why}")
        cov = np.asarray(covariance, dtype=float)
        if not np.all(np.isfinite(cov)):
            raise UserError(f"laser2d {why}: covariance {cov.tolist()}; expected finite numbers")
        particles = gaussian_particles(pose, planar_covariance(cov), self.params.max_particles, self.rng)
        self._reinitialise(particles, stamp, why)
        where = pose_problem(self.grid, pose)
        if where:  # the user's pose, not a drift: said at once, while waiting for the first scan
            self._f.level = "WARN"
            self._f.message = f"{why} {where}: {len(particles)} particles, waiting for a scan"

    def _relocalize(
        self, scan: LaserScan, base: str, odom_pose: np.ndarray, laser_pose: np.ndarray, mirrored: bool
    ) -> bool:
        """Feed the scan to the global search; True when it committed and the filter is seeded at its pose.

        The search gets every valid beam (it subsamples them itself to bbs_max_points), not max_beams.
        """
        beams = scan_beams(self.tf, self.params, scan, len(scan.ranges), False, base, laser_pose, mirrored, odom_pose)
        status = self._reloc.add_scan(float(scan.stamp), beams, laser_pose, odom_pose)
        self._f.stamp = float(scan.stamp)
        if status != "committed":
            return False
        # Seeded as an initial pose at the scan's stamp (initial_std_*: nav2's RViz spread), so the forced first
        # update below integrates no motion and weighs this very scan.
        self._seed(float(scan.stamp), self._reloc.committed_pose, initial_covariance(self.params), "relocalized")
        return True

    def _reinitialise(self, particles: np.ndarray, stamp: float | None, why: str) -> None:
        f, p = self._f, self.params
        restart(f, particles, stamp)
        f.converged = False
        clusters = cluster_particles(f.particles, f.weights)
        f.pose, f.covariance = clusters.means[0], clusters.covariances[0]
        # With the odometry at the pose's stamp, the forced first update integrates the motion since then (nav2
        # handleInitialPose moves the pose by the odom change to "now"); without it the next scan starts afresh.
        f.pf_odom_pose = None
        if stamp is not None:
            f.pf_odom_pose = self._frames.odom_pose_or_none(
                p.odom_frame_id, self._base_frame()[0], stamp, p.transform_tolerance
            )
        f.map_to_odom = map_to_odom(f.pose, f.pf_odom_pose)
        f.level, f.message = "OK", f"{why}: {len(particles)} particles, waiting for a scan"

    def _resample(self) -> np.ndarray:
        """Resample in place; returns the new particles' KLD bins."""
        bins = resample(self._f, self.params, self.rng, self._free_space)
        self._f.converged = converged(self._f.particles)
        return bins

    def base_frame(self) -> str:
        """The base frame in use: base_frame_id, or the odometry's child frame when TF has no base_frame_id."""
        return self._base_frame()[0]

    def _base_frame(self) -> tuple[str, str]:
        """The base frame to use, and a warning when it is not the configured one."""
        return self._frames.base_frame(self.params.base_frame_id)

    def _laser_pose(self, base: str, laser_frame: str, stamp: float) -> tuple[np.ndarray, bool]:
        """(x, y, yaw) of the laser in the base frame, and whether it is mounted upside down."""
        return laser_mount(self.tf, base, laser_frame, stamp, self.params.transform_tolerance)

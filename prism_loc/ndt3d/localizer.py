"""Ndt3dLocalizer: NDT-MCL (Saarinen et al. IROS 2013) over a .pcd map, as a `prism_loc.backend.Estimator`.

One cloud update, composed from the shared stages of `prism_loc.mcl` as laser2d composes its scan update:
  TF (odom -> base, base <- sensor at the cloud's stamp) -> gate on odometry motion -> prepare the cloud (crop,
  downsample, draw, deskew; scan.py) -> propagate (odometry motion model) -> reweight (NDT score with z, roll,
  pitch from the ground grid; sensor.py) -> recovery averages -> resample every resample_interval updates (KLD,
  random poses on the ground; update.py) -> estimate (heaviest cluster, lifted onto the ground) -> map -> odom
  (estimate.py). The filter state is filter_state.py's, the EstimatorState is assembled in state_view.py; this
  file is the flow: which input goes where, and when.
The first cloud after an initial pose always updates, as nav2 does (its pf_init_ flag). Without a pose, global
localization (`prism_loc.global3d.relocalization`) takes the clouds until it commits, then seeds the filter.
"""

from __future__ import annotations

import copy
import time
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import EstimatorState, UpdateResult
from prism_loc.cloud.raw_view import raw_cloud
from prism_loc.errors import UserError
from prism_loc.global3d.relocalization import CloudRelocalization
from prism_loc.maps.pcd import PcdCloud
from prism_loc.mcl.filter import WAITING_MESSAGE, restart, update_due
from prism_loc.mcl.frames import OdometryTf
from prism_loc.mcl.motion import make_motion_model
from prism_loc.mcl.seeding import (
    finite_pose,
    gaussian_particles,
    initial_covariance,
    initial_pose,
    planar_covariance,
)
from prism_loc.messages import LaserScan, Odometry, PointCloud, Transform
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt3d.estimate import cloud_in_map, estimate
from prism_loc.ndt3d.filter_state import Ndt3dFilter, new_counters
from prism_loc.ndt3d.ground import GroundGrid, GroundSampler
from prism_loc.ndt3d.params import GROUND_FIELDS, MAP_FIELDS, Ndt3dParams
from prism_loc.ndt3d.scan import prepare_cloud, sweep_motion
from prism_loc.ndt3d.sensor import NdtSensorModel
from prism_loc.ndt3d.state_view import estimator_state, update_result
from prism_loc.ndt3d.update import height_above_ground, measurement_update
from prism_loc.tf_buffer import TfBuffer, TransformError

MIN_SCAN_POINTS = 10  # fewer points after preprocessing: no update (the score would say nothing)
# The global search's cloud: projected at reloc3d_grid_resolution (0.2 m), so a 0.1 m voxel filter keeps every
# cell's evidence; the cap bounds a 128-ring cloud's cost (the search subsamples its projection to bbs_max_points).
SEARCH_LEAF, SEARCH_MAX_POINTS = 0.1, 30_000  # m, points


class Ndt3dLocalizer:
    """NDT-MCL with planar particles on the map's ground; see the module docstring for one update."""

    name: ClassVar[str] = "ndt3d"
    Params: ClassVar[type] = Ndt3dParams
    map_kind: ClassVar[str] = "point_cloud"  # the session loads a .pcd (prism_loc.maps.pcd.read_pcd) for it
    inputs: ClassVar[tuple[str, ...]] = ("points",)  # PointCloud2 only: a LaserScan topic is not read
    capabilities: ClassVar[frozenset[str]] = frozenset({"particles", "global_localization"})

    def __init__(self, params: Ndt3dParams, cloud_map: PcdCloud | np.ndarray, seed: int = 0) -> None:
        if not isinstance(params, Ndt3dParams):
            raise UserError(f"ndt3d: expected Ndt3dParams, got {type(params).__name__}")
        xyz = cloud_map.xyz if isinstance(cloud_map, PcdCloud) else cloud_map
        self.map_points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(self.map_points) == 0:
            raise UserError("ndt3d: the point-cloud map is empty")
        self.params = params
        self.rng = np.random.default_rng(seed)
        self._frames = OdometryTf()
        self._last_odometry: Odometry | None = None
        self._maps: dict[tuple, NdtVoxelMap] = {}
        self.ndt_map = self._ndt_map(params)
        self.ground = GroundGrid.build(self.map_points, params.ground_cell_size)
        self._sampler = GroundSampler(self.ground)
        self._sensor = self._make_sensor(params)
        self._motion = make_motion_model(params)
        self._reloc = CloudRelocalization(params, self.map_points, self.ground, self.ndt_map)
        self._f = Ndt3dFilter()
        self._raw_cloud: dict[str, Any] | None = None  # drawn before any pose; not filter state, not snapshotted
        self._f.counters = new_counters()
        if params.set_initial_pose:
            why = "initial pose (parameters initial_pose.x/y/yaw)"
            self._seed(None, initial_pose(params), initial_covariance(params), why)

    # -- inputs -------------------------------------------------------------------------------------------

    def set_params(self, params: Ndt3dParams) -> None:
        """Takes effect at the next update; the NDT map and the ground grid are rebuilt only when needed."""
        if not isinstance(params, Ndt3dParams):
            raise UserError(f"ndt3d: expected Ndt3dParams, got {type(params).__name__}")
        self.ndt_map = self._ndt_map(params)
        if any(getattr(params, n) != getattr(self.params, n) for n in GROUND_FIELDS):
            self.ground = GroundGrid.build(self.map_points, params.ground_cell_size)
            self._sampler = GroundSampler(self.ground)
        self.params = params
        self._sensor = self._make_sensor(params)
        self._motion = make_motion_model(params)
        self._reloc.set_params(params, self.ground, self.ndt_map)

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """Re-seed max_particles from N(pose, covariance (3, 3) or (6, 6)); the next cloud updates. A running global
        localization is cancelled: the user's pose wins."""
        self._reloc.cancel()
        self._seed(stamp, pose, covariance, "initial pose")

    def start_global_localization(self, stamp: float | None = None) -> None:
        """Find the robot on the whole map from the next cloud on; the filter stops until the search commits."""
        self._reloc.start(float("nan") if stamp is None else float(stamp))
        f = self._f
        self._f = Ndt3dFilter(counters=f.counters, stamp=stamp, clock=f.clock, cloud_stamps=f.cloud_stamps)
        self._f.message = "relocalization searching"

    @property
    def tf(self) -> TfBuffer:
        return self._frames.buffer

    def add_transform(self, transform: Transform, static: bool) -> None:
        self._frames.add_transform(transform, static)
        if not static:
            self._tick(transform.stamp)

    def add_odometry(self, odometry: Odometry) -> None:
        """Odometry becomes the odom -> child transform, unless /tf already carries that edge."""
        self._last_odometry = odometry
        self._tick(odometry.stamp)
        self._frames.add_odometry(odometry)

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        return None  # a 3D backend: laser scans are for laser2d

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        f, p, c = self._f, self.params, self._f.counters
        stamp = float(cloud.stamp)
        c["clouds_received"] += 1
        f.cloud_stamps.append(stamp)
        self._tick(stamp)
        base, warning = self._base_frame()
        if f.particles is None and p.global_localization_at_start and not self._reloc.ever_started:
            self.start_global_localization(stamp)
            f = self._f
        if f.particles is None and not self._reloc.active:
            f.level, f.message = "OK", WAITING_MESSAGE
            self._raw_cloud = raw_cloud(cloud, self.tf, (p.odom_frame_id, base), p.transform_tolerance)
            return None
        try:
            odom_pose = self.tf.lookup_pose2d(p.odom_frame_id, base, stamp, p.transform_tolerance)
            mount = self.tf.lookup(base, cloud.frame_id, stamp, p.transform_tolerance)
        except TransformError as exc:
            c["tf_failures"] += 1
            c["last_tf_failure_stamp"] = stamp  # the diagnostics: is the last cloud's TF failing?
            f.level = "WARN"
            f.message = f"cloud at {stamp:.3f} s skipped: no TF {p.odom_frame_id} -> {base} -> {cloud.frame_id}: {exc}"
            return None
        motion = None
        if p.deskew_cloud and cloud.time is not None:
            motion = sweep_motion(self.tf, p.odom_frame_id, base, stamp, p.transform_tolerance, self._last_odometry)
        if self._reloc.active:
            if not self._relocalize(cloud, mount, odom_pose, motion):
                return None
            f = self._f  # committed: seeded at the committed pose, and this cloud is its first update
        first = f.pf_odom_pose is None
        if not update_due(f, odom_pose, p.update_min_d, p.update_min_a):
            c["gated_clouds"] += 1
            return None
        start = time.perf_counter()
        prepared = prepare_cloud(
            cloud,
            mount,
            min_range=p.scan_min_range,
            max_range=p.scan_max_range,
            min_height=p.scan_min_height,
            max_height=p.scan_max_height,
            leaf_size=p.scan_leaf_size,
            max_points=p.scan_points,
            rng=self.rng,
            motion=motion,
            above_ground=height_above_ground(f, self._sensor, self.ground, odom_pose),
            ground_clearance=p.score_ground_clearance,
        )
        points = prepared.points
        if len(points) < MIN_SCAN_POINTS:
            c["empty_clouds"] += 1
            f.level = "WARN"
            f.message = (
                f"cloud at {stamp:.3f} s: {len(points)} of {prepared.received} points left after the range / height "
                f"crops (scan_min_range .. scan_max_range, scan_min_height .. scan_max_height): no update"
            )
            return None

        ess, bins, zrp = measurement_update(
            f, p, self._sensor, self._motion, self._sampler, points, odom_pose, first, self.rng
        )
        update_ms = (time.perf_counter() - start) * 1e3

        estimate(f, self._sensor, bins, zrp, odom_pose)
        pose6 = np.concatenate([f.position, [*f.roll_pitch, f.pose[2]]])
        f.cloud = {"points": cloud_in_map(pose6, points), "values": self._sensor.point_values(pose6, points)}
        f.stamp = stamp
        problems = [warning] if warning else []
        if prepared.deskew_note and p.deskew_cloud:
            problems.append(f"cloud at {stamp:.3f} s not deskewed: {prepared.deskew_note}")
        f.level, f.message = ("WARN", "; ".join(problems)) if problems else ("OK", "tracking")
        c.update(
            n_eff=ess,
            update_ms=update_ms,
            points_used=len(points),
            points_received=prepared.received,
            points_cropped=prepared.cropped,
            ground_points_left_out=prepared.ground_left_out,
            ground_share=prepared.ground_left_out / max(prepared.downsampled, 1),
            deskewed=float(prepared.deskewed),
            mean_point_score=float(f.cloud["values"].mean()),
            last_update_stamp=stamp,
        )
        c["updates"] += 1
        return update_result(f, stamp, ess, update_ms)

    # -- snapshots and state ------------------------------------------------------------------------------

    def snapshot(self) -> Any:
        return copy.deepcopy(
            {
                "filter": self._f,
                "rng": self.rng.bit_generator.state,
                "frames": self._frames,
                "last_odometry": self._last_odometry,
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
        self._last_odometry = s["last_odometry"]
        self._raw_cloud = None  # the replay from the snapshot brings the next one
        self._reloc.restore(s["relocalization"])

    def measurement_field(self) -> np.ndarray | None:
        return None  # no 2D field: the NDT voxels are drawn as ellipsoids

    def map_to_odom(self) -> np.ndarray | None:
        """`state().map_to_odom` without copying the particles and drawables (the session asks after every update)."""
        return None if self._f.map_to_odom is None else self._f.map_to_odom.copy()

    def state(self) -> EstimatorState:
        state = estimator_state(self._f, self.ndt_map, self.ground, self.tf.rejected, self._raw_cloud)
        self._reloc.fill_state(state)
        return state

    # -- internals ----------------------------------------------------------------------------------------

    def _ndt_map(self, params: Ndt3dParams) -> NdtVoxelMap:
        """The NDT map for these parameters; the last two built are kept (a seek restores older parameters)."""
        key = tuple(getattr(params, n) for n in MAP_FIELDS)
        if key not in self._maps:
            if len(self._maps) >= 2:
                self._maps.pop(next(iter(self._maps)))
            self._maps[key] = NdtVoxelMap.build(self.map_points, *key)
        return self._maps[key]

    def _make_sensor(self, p: Ndt3dParams) -> NdtSensorModel:
        return NdtSensorModel(self.ndt_map, self.ground, p.ndt_outlier_ratio, p.likelihood_temperature, p.base_height)

    def _tick(self, stamp: float) -> None:
        f = self._f
        f.clock = float(stamp) if not np.isfinite(f.clock) else max(f.clock, float(stamp))

    def _seed(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray, why: str) -> None:
        pose = finite_pose(pose, f"ndt3d {why}")
        p, f = self.params, self._f
        particles = gaussian_particles(pose, planar_covariance(covariance), p.max_particles, self.rng)
        restart(f, particles, stamp)
        f.pf_odom_pose = None
        if stamp is not None:  # the forced first update then integrates the motion since the pose's stamp
            f.pf_odom_pose = self._frames.odom_pose_or_none(
                p.odom_frame_id, self._base_frame()[0], stamp, p.transform_tolerance
            )
        estimate(f, self._sensor, None, self._sensor.z_roll_pitch(particles), f.pf_odom_pose)
        f.level, f.message = "OK", f"{why}: {len(particles)} particles, waiting for a cloud"

    def _relocalize(self, cloud: PointCloud, mount, odom_pose: np.ndarray, motion) -> bool:
        """Feed the cloud to the global search; True when it committed and the filter is seeded at its pose. The
        search gets the cropped, deskewed cloud at SEARCH_LEAF, not the filter's draw of scan_points."""
        p, stamp = self.params, float(cloud.stamp)
        prepared = prepare_cloud(cloud, mount, min_range=p.scan_min_range, max_range=p.scan_max_range,
                                 min_height=p.scan_min_height, max_height=p.scan_max_height, leaf_size=SEARCH_LEAF,
                                 max_points=SEARCH_MAX_POINTS, rng=self.rng, motion=motion)  # fmt: skip
        committed = self._reloc.add_cloud(stamp, prepared.points, np.asarray(mount[0]), odom_pose, self.rng)
        self._f.stamp = stamp
        if committed is None:
            self._f.message = f"relocalization {self._reloc.search.status}"
            return False
        # seeded as an initial pose at the cloud's stamp, so the forced first update integrates no motion
        planar = np.array([committed[0, 3], committed[1, 3], np.arctan2(committed[1, 0], committed[0, 0])])
        self._seed(stamp, planar, initial_covariance(p), "relocalized")
        return True

    def _base_frame(self) -> tuple[str, str]:
        """The base frame to use, and a warning when it is not the configured one."""
        return self._frames.base_frame(self.params.base_frame_id)

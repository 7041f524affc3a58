"""Lidar3dLocalizer: LiDAR-only 6-DoF tracking against a .pcd map, as a `prism_loc.backend.Estimator`.

One cloud (hdl_localization with `use_imu: false`, Autoware's ndt_scan_matcher without a twist source):
  mount (TF base_link <- cloud frame; a frame TF does not know is taken as base_link) -> predict base_link at the
  cloud's stamp at the constant velocity of the last two accepted registrations (motion.py) -> prepare the cloud
  (crop, downsample, draw, deskew with that velocity when it has per-point times: ndt3d's `prepare_cloud`) ->
  register coarse then fine from the prediction (matching.py) -> accepted: the pose, its covariance and the new
  velocity; refused: the prediction, its covariance grown by the prediction_*_std, WARN; `max_refused_scans` in a
  row: ERROR (lost), the velocity dropped, each scan registered from the last accepted pose until one is accepted.
The pose is published as map -> base_link, or map -> odom when the log has an odom -> base_link TF (REP-105).
Seeds: /initialpose, a click or the parameters; planar ones stand on the map's ground (seed.py). Without one, global
localization (`prism_loc.global3d`, its hypotheses moving at constant velocity) takes the clouds until it commits;
a lost track (max_refused_scans) starts it again when `global_localization_at_start` is set.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from prism_loc.backend import PLANAR_ROWS, EstimatorState, UpdateResult
from prism_loc.cloud import ConstantTwist
from prism_loc.cloud.raw_view import RAW_TF_TOLERANCE_S, raw_cloud
from prism_loc.errors import UserError
from prism_loc.geometry import compose, inverse, quaternion_from_rpy
from prism_loc.global3d.relocalization import CloudRelocalization
from prism_loc.lidar3d.matching import MIN_SCAN_POINTS, NdtPyramid
from prism_loc.lidar3d.motion import body_twist, predict, se3_matrix
from prism_loc.lidar3d.params import GROUND_FIELDS, Lidar3dParams
from prism_loc.lidar3d.seed import seed_pose
from prism_loc.maps.pcd import PcdCloud
from prism_loc.messages import LaserScan, Odometry, PointCloud, Transform
from prism_loc.ndt.euler import pose_vector
from prism_loc.ndt.voxel_map import ellipsoids_near
from prism_loc.ndt3d.ground import GroundGrid
from prism_loc.ndt3d.localizer import SEARCH_LEAF, SEARCH_MAX_POINTS
from prism_loc.ndt3d.scan import prepare_cloud
from prism_loc.tf_buffer import TfBuffer, TransformError

WAITING_MESSAGE = "waiting for initial pose"
COUNTERS = ("clouds_received", "updates", "refused", "refused_in_a_row", "lost_count", "empty_clouds",
            "tf_failures", "initial_poses")  # fmt: skip


@dataclass
class _Track:
    """Everything that changes while tracking: what snapshot() copies."""

    pose: np.ndarray | None = None  # (4, 4) map <- base_link at `stamp`
    covariance: np.ndarray | None = None  # (6, 6) ROS order
    stamp: float | None = None  # s, of `pose` (None: a seed from the parameters, before any cloud)
    # (time, pose, covariance) of the last accepted scan at its sweep's middle (stamp + mean point time)
    anchor: tuple[float, np.ndarray, np.ndarray] | None = None
    twist: np.ndarray | None = None  # (6,) v w in base_link, m/s rad/s; None: not known (zero velocity predicted)
    level: str = "OK"
    message: str = WAITING_MESSAGE
    cloud: dict[str, np.ndarray] | None = None  # drawables["cloud"] of the last registration
    counters: dict[str, float] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)  # the last registration's numbers


class Lidar3dLocalizer:
    """Constant-velocity prediction and NDT registration of every cloud; see the module docstring."""

    name: ClassVar[str] = "lidar3d"
    Params: ClassVar[type] = Lidar3dParams
    map_kind: ClassVar[str] = "point_cloud"
    inputs: ClassVar[tuple[str, ...]] = ("points",)
    capabilities: ClassVar[frozenset[str]] = frozenset({"global_localization"})
    needs_odometry: ClassVar[bool] = False  # LiDAR alone: it publishes map -> base_link

    def __init__(self, params: Lidar3dParams, cloud_map: PcdCloud | np.ndarray, seed: int = 0) -> None:
        self._check(params)
        xyz = cloud_map.xyz if isinstance(cloud_map, PcdCloud) else cloud_map
        self.map_points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if len(self.map_points) == 0:
            raise UserError("lidar3d: the point-cloud map is empty")
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.tf = TfBuffer()
        self.ndt = NdtPyramid(self.map_points, params)
        self.ground = GroundGrid.build(self.map_points, params.ground_cell_size)
        self._reloc = CloudRelocalization(params, self.map_points, self.ground, self.ndt.fine)
        self._t = _Track(counters=dict.fromkeys(COUNTERS, 0))
        self._raw_cloud: dict[str, Any] | None = None  # drawn before any pose; not tracking state, not snapshotted
        if params.set_initial_pose:
            p = params
            pose = [p.initial_pose_x, p.initial_pose_y, p.initial_pose_z, p.initial_pose_roll, p.initial_pose_pitch,
                    p.initial_pose_yaw]  # fmt: skip
            covariance = np.diag([p.initial_std_x, p.initial_std_y, p.initial_std_yaw]) ** 2
            self._seed(None, np.array(pose), covariance, "initial pose (parameters initial_pose.*)")

    # -- inputs -------------------------------------------------------------------------------------------

    def set_params(self, params: Lidar3dParams) -> None:
        """Takes effect at the next cloud; NDT maps and the ground grid are rebuilt only when their fields change."""
        self._check(params)
        self.ndt.configure(params)
        if any(getattr(params, n) != getattr(self.params, n) for n in GROUND_FIELDS):
            self.ground = GroundGrid.build(self.map_points, params.ground_cell_size)
        self.params = params
        self._reloc.set_params(params, self.ground, self.ndt.fine)

    def set_initial_pose(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray) -> None:
        """Track from pose (3,) x y yaw (z, roll, pitch from the ground) or (6,) x y z roll pitch yaw, covariance
        (3, 3) or (6, 6); the velocity is forgotten, the next cloud registers from the pose. A running global
        localization is cancelled: the user's pose wins."""
        self._reloc.cancel()
        self._seed(stamp, pose, covariance, "initial pose")

    def start_global_localization(self, stamp: float | None = None) -> None:
        """Find the sensor on the whole map from the next cloud on; tracking stops until the search commits."""
        self._reloc.start(float("nan") if stamp is None else float(stamp))
        self._t = _Track(counters=self._t.counters, message="relocalization searching")

    def add_transform(self, transform: Transform, static: bool) -> None:
        self.tf.add(transform, static)

    def add_odometry(self, odometry: Odometry) -> None:
        return None  # LiDAR only: odometry is not read (an odom -> base_link TF only frames the output)

    def add_scan(self, scan: LaserScan) -> UpdateResult | None:
        return None  # a 3D backend: laser scans are for laser2d

    def add_point_cloud(self, cloud: PointCloud) -> UpdateResult | None:
        t, p, c = self._t, self.params, self._t.counters
        stamp = float(cloud.stamp)
        c["clouds_received"] += 1
        if t.pose is None and p.global_localization_at_start and not self._reloc.ever_started:
            self.start_global_localization(stamp)
            t = self._t
        if t.pose is None and not self._reloc.active:
            t.level, t.message = "OK", WAITING_MESSAGE
            # in odom when the log has odom -> base_link, else at base_link (or the sensor) on the origin
            self._raw_cloud = raw_cloud(cloud, self.tf, (p.odom_frame_id, p.base_frame_id), RAW_TF_TOLERANCE_S)
            return None
        mount, note = self._mount(cloud.frame_id, stamp)
        if mount is None:
            c["tf_failures"] += 1
            t.values["last_tf_failure_stamp"] = stamp  # the diagnostics: is the last cloud's TF failing?
            t.level, t.message = "WARN", f"cloud at {stamp:.3f} s skipped: {note}"
            return None
        if self._reloc.active and not self._relocalize(cloud, mount):
            return None
        t = self._t  # committed: seeded at the committed pose, and this cloud registers from it
        start = time.perf_counter()
        # the sweep's middle (s after the stamp): a registration is unbiased there whatever the twist error
        middle = 0.0 if cloud.time is None else float(np.mean(cloud.time))
        predicted = t.pose
        if t.twist is not None and t.anchor is not None:
            predicted = predict(t.anchor[1], t.twist, stamp - t.anchor[0])
        motion = None if t.twist is None or not p.deskew_cloud else ConstantTwist(t.twist[:3], t.twist[3:])
        prepared = prepare_cloud(
            cloud, mount, min_range=p.scan_min_range, max_range=p.scan_max_range, min_height=-np.inf,
            max_height=np.inf, leaf_size=p.scan_leaf_size, max_points=p.scan_points, rng=self.rng, motion=motion,
        )  # fmt: skip
        points = prepared.points
        if len(points) < MIN_SCAN_POINTS:
            c["empty_clouds"] += 1
            t.level = "WARN"
            t.message = (
                f"cloud at {stamp:.3f} s: {len(points)} of {prepared.received} points left after the range crop "
                "(scan_min_range .. scan_max_range): no registration"
            )
            return None
        match = self.ndt.register(points, predicted)
        if isinstance(match, str):
            return self._refuse(stamp, predicted, match)
        transform = match.transform
        t.cloud = {"points": (points @ transform[:3, :3].T + transform[:3, 3]).astype(np.float32),
                   "values": self.ndt.point_values(transform, points)}  # fmt: skip
        update_ms = (time.perf_counter() - start) * 1e3
        t.values.update(score_per_point=match.score_per_point, iterations=float(match.iterations),
                        update_ms=update_ms, points_used=float(len(points)), points_received=float(prepared.received),
                        deskewed=float(prepared.deskewed), sweep_middle=middle)  # fmt: skip
        if match.refusal:
            return self._refuse(stamp, predicted, match.refusal)
        self._accept(stamp, middle, match.transform, match.covariance, t.twist if prepared.deskewed else None)
        c["updates"] += 1
        c["refused_in_a_row"] = 0
        t.level, t.message = "OK", "tracking" + (f" ({note})" if note else "")
        return self._result(update_ms)

    # -- snapshots and state ------------------------------------------------------------------------------

    def snapshot(self) -> Any:
        return copy.deepcopy({"track": self._t, "rng": self.rng.bit_generator.state, "tf": self.tf,
                              "params": self.params, "relocalization": self._reloc.snapshot()})  # fmt: skip

    def restore(self, snapshot: Any) -> None:
        s = copy.deepcopy(snapshot)
        self.set_params(s["params"])
        self._t, self.tf = s["track"], s["tf"]
        self._raw_cloud = None  # the replay from the snapshot brings the next one
        self.rng.bit_generator.state = s["rng"]
        self._reloc.restore(s["relocalization"])

    def measurement_field(self) -> np.ndarray | None:
        return None  # no 2D field: the NDT voxels are drawn as ellipsoids

    def map_to_odom(self) -> np.ndarray | None:
        """`state().map_to_odom` without the drawables (the session asks after every update)."""
        if self._t.pose is None:
            return None
        return self._map_to_odom(self._pose()[2])

    def state(self) -> EstimatorState:
        t = self._t
        g = self.ground
        drawables: dict[str, Any] = {
            "ground": {"origin": g.origin.copy(), "cell": g.cell_size, "heights": g.height.copy()}
        }
        diagnostics: dict[str, Any] = {**t.counters, **t.values, "ndt_voxels": float(len(self.ndt.fine))}
        if t.pose is None:
            if self._raw_cloud is not None:
                drawables["raw_cloud"] = dict(self._raw_cloud)  # new arrays per cloud, never changed
            state = EstimatorState(level=t.level, message=t.message, diagnostics=diagnostics, drawables=drawables)
            self._reloc.fill_state(state)
            return state
        position, orientation, pose, cov6 = self._pose()
        if t.cloud is not None:
            drawables["cloud"] = {k: v.copy() for k, v in t.cloud.items()}
        drawables["ellipsoids"] = ellipsoids_near(self.ndt.fine, position)
        diagnostics.update(covariance_trace_position=float(np.trace(cov6[:3, :3])),
                           speed=float("nan") if t.twist is None else float(np.linalg.norm(t.twist[:3])))  # fmt: skip
        twist_covariance = None if t.twist is None else np.zeros((6, 6))  # not estimated: the difference of two poses
        state = EstimatorState(
            stamp=t.stamp,
            initialized=True,
            pose=pose,
            covariance=cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(),
            position=position,
            orientation=orientation,
            pose_covariance=cov6,
            twist=None if t.twist is None else t.twist.copy(),
            twist_covariance=twist_covariance,
            map_to_odom=self._map_to_odom(pose),
            level=t.level,
            message=t.message,
            diagnostics=diagnostics,
            drawables=drawables,
        )
        self._reloc.fill_state(state)
        return state

    # -- internals ----------------------------------------------------------------------------------------

    @staticmethod
    def _check(params: Any) -> None:
        if not isinstance(params, Lidar3dParams):
            raise UserError(f"lidar3d: expected Lidar3dParams, got {type(params).__name__}")

    def _seed(self, stamp: float | None, pose: np.ndarray, covariance: np.ndarray, why: str) -> None:
        transform, cov6 = seed_pose(pose, covariance, self.ground, self.params.base_height, f"lidar3d {why}")
        counters = self._t.counters
        counters["initial_poses"] += 1
        counters["refused_in_a_row"] = 0
        self._t = _Track(pose=transform, covariance=cov6, stamp=stamp, counters=counters)
        self._t.message = f"{why}: waiting for a cloud"

    def _mount(self, frame: str, stamp: float) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
        """(base_link <- cloud frame, a note): identity when TF does not know the cloud's frame (a log of clouds
        alone, in the sensor's frame); None with the reason when TF knows it but cannot join it to base_link."""
        base = self.params.base_frame_id
        try:
            return self.tf.lookup(base, frame, stamp, 1.0), ""
        except TransformError as exc:
            if frame.lstrip("/") in self.tf.frames:
                return None, f"no TF {base} <- {frame}: {exc}"
        return (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), f"no TF for {frame}: taken as {base}"

    def _accept(
        self, stamp: float, middle: float, transform: np.ndarray, covariance: np.ndarray, used: np.ndarray | None
    ) -> None:
        """An accepted registration of the points deskewed to the stamp with the twist `used` (None: not deskewed).

        The velocity comes from the poses at the sweeps' middles (stamp + middle): a twist error e bends a deskewed
        sweep about its middle, so the registration there is unbiased to first order, where the pose at the stamp
        is off by middle x e. Twists from stamp poses feed that error back (e_k = -e_{k-1} / 2 + e_{k-2} / 2 for a
        sweep as long as the scan period: an oscillation that does not decay, seen on maps/sample3d), as KISS-ICP
        avoids by deskewing to the sweep's middle (kiss_icp DeSkewScan: mid_pose_timestamp 0.5)."""
        t = self._t
        mid = transform if used is None else transform @ se3_matrix(used * middle)
        if t.anchor is not None and stamp + middle > t.anchor[0]:
            t.twist = body_twist(t.anchor[1], mid, stamp + middle - t.anchor[0])
        t.pose = mid if t.twist is None else mid @ se3_matrix(-t.twist * middle)
        t.covariance, t.stamp = covariance, stamp
        t.anchor = (stamp + middle, mid, covariance)

    def _refuse(self, stamp: float, predicted: np.ndarray, why: str) -> None:
        """A refused registration: the prediction with a grown covariance; lost after max_refused_scans."""
        t, p, c = self._t, self.params, self._t.counters
        c["refused"] += 1
        c["refused_in_a_row"] += 1
        since = 0.0 if t.anchor is None else stamp - t.anchor[0]
        grown = np.diag([p.prediction_position_std**2] * 3 + [p.prediction_rotation_std**2] * 3) * since**2
        base_cov = t.covariance if t.anchor is None else t.anchor[2]
        t.covariance = base_cov + grown
        t.pose, t.stamp = predicted, stamp
        text = f"registration at {stamp:.3f} s refused: {why}"
        if c["refused_in_a_row"] < p.max_refused_scans:
            t.level, t.message = "WARN", f"{text}; pose predicted at constant velocity"
            return None
        if c["refused_in_a_row"] == p.max_refused_scans:
            c["lost_count"] += 1
            if p.global_localization_at_start:  # recovery: the whole map searched again from the next cloud
                self.start_global_localization(stamp)
                self._t.message = f"lost ({text}): relocalization searching"
                return None
        t.twist = None  # a velocity that lost the map would carry the prediction further away
        if t.anchor is not None:
            t.pose = t.anchor[1]
        t.level = "ERROR"
        t.message = (
            f"lost: {int(c['refused_in_a_row'])} registrations in a row refused (max_refused_scans); last: {text}; "
            "registering from the last accepted pose: give an initial pose"
        )
        return None

    def _relocalize(self, cloud: PointCloud, mount) -> bool:
        """Feed the cloud to the global search (no odometry: its hypotheses move at constant velocity); True when it
        committed and tracking starts at the committed pose."""
        p, stamp = self.params, float(cloud.stamp)
        prepared = prepare_cloud(cloud, mount, min_range=p.scan_min_range, max_range=p.scan_max_range,
                                 min_height=-np.inf, max_height=np.inf, leaf_size=SEARCH_LEAF,
                                 max_points=SEARCH_MAX_POINTS, rng=self.rng, motion=None)  # fmt: skip
        committed = self._reloc.add_cloud(stamp, prepared.points, np.asarray(mount[0]), None, self.rng)
        if committed is None:
            self._t.message = f"relocalization {self._reloc.search.status}"
            return False
        covariance = np.diag([p.initial_std_x, p.initial_std_y, p.initial_std_yaw]) ** 2
        self._seed(stamp, pose_vector(committed), covariance, "relocalized")
        return True

    def _pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position (3,), orientation (4,) x y z w, planar x y yaw (3,), covariance (6, 6)) of the estimate."""
        t = self._t
        x, y, z, roll, pitch, yaw = pose_vector(t.pose)
        return np.array([x, y, z]), quaternion_from_rpy(roll, pitch, yaw), np.array([x, y, yaw]), t.covariance.copy()

    def _result(self, update_ms: float) -> UpdateResult:
        position, orientation, pose, cov6 = self._pose()
        return UpdateResult(self._t.stamp, pose, cov6[np.ix_(PLANAR_ROWS, PLANAR_ROWS)].copy(), particle_count=0,
                            ess=0.0, update_ms=update_ms, position=position, orientation=orientation,
                            pose_covariance=cov6)  # fmt: skip

    def _map_to_odom(self, pose: np.ndarray) -> np.ndarray | None:
        """map -> odom (x y yaw) with an odom -> base_link TF at the estimate's stamp (REP-105); None without."""
        p = self.params
        try:
            odom_base = self.tf.lookup_pose2d(p.odom_frame_id, p.base_frame_id, self._t.stamp)
        except TransformError:
            return None
        return compose(pose, inverse(odom_base))

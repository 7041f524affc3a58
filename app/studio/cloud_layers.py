"""Layers of the 3D view: the point-cloud map, the backend's drawables by kind, the 6-DoF pose and its 3D path.

Generic by kind, like the rest of the studio: `MapCloudLayer` draws `frame.map_cloud` whatever map it came
from, `ScoredCloudLayer` and `EllipsoidLayer` draw `state.drawables["cloud"]` / `["ellipsoids"]` whatever
backend filled them, and the pose layers draw the full pose a backend reports (`position` / `orientation`).
A planar backend fills none of these, so laser2d's scene is exactly what the planar layers draw.

Positions go to viser as float32 (`precision="float32"`): viser's default float16 has a 6 cm step at 100 m.
Everything costly is redrawn only when its input changed: the map cloud per map object, the drawables per
content (`drawing3d.content_key`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio import drawing, drawing3d
from app.studio.frame import Frame
from app.studio.layers import AXES_RGB, Layer, rgb
from app.studio.marker_size import robot_size_m
from app.studio.robot_layers import RAW_SCAN_LEGEND, RAW_SCAN_RGB
from prism_loc.backend import full_pose

MAP_POINT_SIZE_M = 0.05
SCAN_POINT_SIZE_M = 0.15  # three times the map's, so the scored scan reads on top of it from a whole-map view
ICOSPHERE_SUBDIVISIONS = 1  # 42 vertices, 80 faces per ellipsoid: round enough at voxel sizes of 0.5 - 2 m
ELLIPSOID_SIGMA = 2.0
MAX_ELLIPSOIDS = 3000  # nearest the robot; the backend already limits them, this keeps the browser's share bounded
POSE_AXES_M = 1.0  # 6-DoF axes before any camera: readable beside a 0.6 m planar estimate frame and over a 100 m map
PATH_3D_THICKNESS = 0.04


class MapCloudLayer(Layer):
    """A point-cloud map, coloured by height (viridis), drawn once per map object.

    At most `drawing3d.MAX_DISPLAY_POINTS` points, a fixed-seed sample taken once per map. While hidden a new
    map is only remembered and drawn when the layer is shown.
    """

    key = "map_cloud"
    label = "Map cloud"
    legend = ((tuple(rgb(c) for c in drawing.MAP_HEIGHT_STOPS[[0, 2, 4]]), "map cloud by height, low to high"),)

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._cloud: np.ndarray | None = None
        self._drawn_for: np.ndarray | None = None  # held, not its id: a freed array's id can come back
        self.drawn = 0

    @Layer.visible.setter
    def visible(self, value: bool) -> None:
        Layer.visible.fset(self, value)
        if value:
            self._redraw()

    def offered(self, frame: Frame) -> bool:
        return frame.map_cloud is not None

    def update(self, frame: Frame) -> None:
        self._cloud = frame.map_cloud
        self._redraw()

    def _redraw(self) -> None:
        cloud = self._cloud
        if cloud is self._drawn_for or (cloud is not None and not self.visible):
            return
        self._drawn_for = cloud
        if cloud is None or len(cloud) == 0:
            self._drop("points")
            self.drawn = 0
            return
        xyz = np.asarray(cloud, dtype=np.float32).reshape(-1, 3)[drawing3d.display_subsample(cloud)]
        handle = self.scene.add_point_cloud(
            f"/{self.key}/points",
            xyz,
            drawing.height_colors(xyz[:, 2], stops=drawing.MAP_HEIGHT_STOPS),
            point_size=MAP_POINT_SIZE_M,
            point_shape="square",
            point_shading="flat",
            precision="float32",
        )
        self._keep("points", handle)
        self.drawn = len(xyz)


class ScoredCloudLayer(Layer):
    """`drawables["cloud"]`: the last scan at the estimate, each point red (value 0, bad) to green (1, good)."""

    key = "scored_cloud"
    label = "Scan cloud, scored"
    drawable = "cloud"  # the drawables kind this layer shows
    point_size = None  # m; None: SCAN_POINT_SIZE_M
    legend = ((tuple(rgb(c) for c in drawing.SCORE_STOPS), "scan by score, poor to good"),)

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._shown: tuple | None = None

    def offered(self, frame: Frame) -> bool:
        return self.drawable in frame.state.drawables

    def update(self, frame: Frame) -> None:
        cloud = frame.state.drawables.get(self.drawable)
        if cloud is None or len(cloud["points"]) == 0:
            self._drop("points")
            self._shown = None
            return
        if not self.visible:
            return
        points, values = cloud["points"], cloud.get("values")
        key = drawing3d.content_key(points, np.zeros(0) if values is None else values)
        if key == self._shown:
            return
        self._shown = key
        xyz = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        colors = self._colors(values, len(xyz))
        handle = self._handles.get("points")
        if handle is None:
            handle = self.scene.add_point_cloud(
                f"/{self.key}/points",
                xyz,
                colors,
                point_size=self.point_size or SCAN_POINT_SIZE_M,
                point_shape="circle",
                precision="float32",
            )
            self._keep("points", handle)
        else:
            handle.points, handle.colors = xyz, colors

    def _colors(self, values: np.ndarray | None, count: int) -> np.ndarray:
        return drawing.colormap(np.ones(count) if values is None else values, drawing.SCORE_STOPS)


class RawCloudLayer(ScoredCloudLayer):
    """`drawables["raw_cloud"]`: before any pose, the last cloud as received, grey, in the odom frame drawn with
    map = odom as RViz does with no map -> odom (or at the origin without odometry): the walls the robot sees, so
    the user can tell where to click. A pose ends it; the scored cloud at the estimate takes its place."""

    key = "raw_cloud"
    label = "Scan cloud, before a pose"
    drawable = "raw_cloud"

    def legend_rows(self, frame: Frame) -> tuple:
        raw = frame.state.drawables.get(self.drawable)
        if not self.visible or raw is None:
            return ()
        if raw.get("frame") == getattr(frame.params, "odom_frame_id", "odom"):
            return (((RAW_SCAN_RGB,), RAW_SCAN_LEGEND),)
        return (((RAW_SCAN_RGB,), "scan at the origin (no odometry), no pose yet: click where it fits"),)

    def _colors(self, values: np.ndarray | None, count: int) -> np.ndarray:
        return np.tile(np.array(RAW_SCAN_RGB, dtype=np.uint8), (count, 1))


class MarkerLayer(ScoredCloudLayer):
    """`drawables["markers"]`: a few points of interest, e.g. GNSS fixes, green when accepted (1), red when
    rejected (0) by the filter's gate; drawn larger than scan points."""

    key = "markers"
    label = "Fixes (accepted / rejected)"
    drawable = "markers"
    point_size = 0.25
    legend = (
        ((rgb(drawing.SCORE_STOPS[-1]),), "GNSS fix fused"),
        ((rgb(drawing.SCORE_STOPS[0]),), "GNSS fix rejected"),
    )


class EllipsoidLayer(Layer):
    """`drawables["ellipsoids"]`: 2-sigma ellipsoids (e.g. NDT voxels) coloured by value (plasma), one batched mesh.

    One unit icosphere, instanced: each voxel's instance carries the rotation and per-axis scale of its
    covariance's square root (`drawing3d.ellipsoid_instances`), so the browser receives 10 numbers per voxel
    instead of 42 vertices. At most MAX_ELLIPSOIDS, the nearest the estimate. Re-sent only when what is
    selected changed; off by default (a diagnostic view that hides the scan behind it).
    """

    key = "ellipsoids"
    label = "NDT voxels (2-sigma)"
    default_visible = False
    legend = ((tuple(rgb(c) for c in drawing.PLANARITY_STOPS), "NDT voxels by planarity, blob to plane"),)

    def offered(self, frame: Frame) -> bool:
        return "ellipsoids" in frame.state.drawables

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self.sphere = drawing3d.unit_icosphere(ICOSPHERE_SUBDIVISIONS)
        self._shown: tuple | None = None
        self.drawn = 0

    @Layer.visible.setter
    def visible(self, value: bool) -> None:
        Layer.visible.fset(self, value)
        if not value:
            self._shown = None  # shown again: redraw from the next frame, whatever came meanwhile

    def update(self, frame: Frame) -> None:
        ellipsoids = frame.state.drawables.get("ellipsoids")
        if ellipsoids is None or len(ellipsoids["means"]) == 0:
            self._drop("mesh")
            self._shown, self.drawn = None, 0
            return
        if not self.visible:
            return
        means = np.asarray(ellipsoids["means"], dtype=np.float64).reshape(-1, 3)
        covariances = np.asarray(ellipsoids["covariances"], dtype=np.float64).reshape(-1, 3, 3)
        values = ellipsoids.get("values")
        values = np.ones(len(means)) if values is None else np.asarray(values, dtype=np.float64).reshape(-1)
        if len(means) > MAX_ELLIPSOIDS:
            near = self._nearest(frame, means)
            means, covariances, values = means[near], covariances[near], values[near]
        key = drawing3d.content_key(means, covariances, values)
        if key == self._shown:
            return
        self._shown = key
        wxyzs, scales = drawing3d.ellipsoid_instances(covariances, ELLIPSOID_SIGMA)
        handle = self.scene.add_batched_meshes_simple(
            f"/{self.key}/mesh",
            *self.sphere,
            batched_wxyzs=wxyzs.astype(np.float32),
            batched_positions=means.astype(np.float32),
            batched_scales=scales.astype(np.float32),
            batched_colors=drawing.colormap(values, drawing.PLANARITY_STOPS),
            lod="off",
            opacity=0.55,
            cast_shadow=False,
            receive_shadow=False,
        )
        self._keep("mesh", handle)
        self.drawn = len(means)

    @staticmethod
    def _nearest(frame: Frame, means: np.ndarray) -> np.ndarray:
        """Indices (ascending) of the MAX_ELLIPSOIDS means nearest the estimate (the first ones without one)."""
        state = frame.state
        if state.pose is None and state.position is None:
            return np.arange(MAX_ELLIPSOIDS)
        centre = state.position if state.position is not None else np.array([*np.asarray(state.pose)[:2], 0.0])
        d2 = np.sum((means - np.asarray(centre, dtype=np.float64)) ** 2, axis=1)
        return np.sort(np.argpartition(d2, MAX_ELLIPSOIDS - 1)[:MAX_ELLIPSOIDS])


class PoseAxesLayer(Layer):
    """The 6-DoF estimate as axes (x red, y green, z blue), when the backend reports a full pose.

    A planar backend leaves `position` and `orientation` None; its pose is the planar estimate frame's
    (`EstimateLayer`), so nothing is drawn twice. Sized as the planar robot (`marker_size.robot_size_m`) once a
    browser reports its camera; POSE_AXES_M before.
    """

    key = "pose3d"
    label = "Estimate, 6-DoF"
    legend = ((AXES_RGB, "robot axes x, y, z"),)

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self.size_m = POSE_AXES_M

    def offered(self, frame: Frame) -> bool:
        return frame.state.position is not None

    def update(self, frame: Frame) -> None:
        state = frame.state
        if state.pose is None or (state.position is None and state.orientation is None):
            self._drop("frame")
            return
        position, orientation, _ = full_pose(
            state.pose, state.covariance, state.position, state.orientation, state.pose_covariance
        )
        size = POSE_AXES_M if frame.view_height_m is None else robot_size_m(None, frame.view_height_m)
        handle = self._handles.get("frame")
        if handle is None or size != self.size_m:
            self.size_m = size
            handle = self.scene.add_frame(
                f"/{self.key}/frame", axes_length=size, axes_radius=0.05 * size, origin_radius=0.1 * size
            )
            self._keep("frame", handle)
        handle.position, handle.wxyz = position, drawing3d.wxyz_from_xyzw(orientation)


class PoseCovarianceLayer(Layer):
    """The 6-DoF estimate's 2-sigma position ellipsoid (the x y z block of `pose_covariance`), when the backend
    reports a full pose with its covariance (ndt3d, fusion3d); a planar backend's 2-sigma ellipse is `EstimateLayer`'s.
    """

    key = "pose_covariance"
    label = "Estimate, 2-sigma ellipsoid"
    legend = ((((255, 0, 200),), "2-sigma position"),)

    def offered(self, frame: Frame) -> bool:
        return frame.state.pose_covariance is not None

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self.sphere = drawing3d.unit_icosphere(2)

    def update(self, frame: Frame) -> None:
        state = frame.state
        if state.pose is None or state.position is None or state.pose_covariance is None:
            self._drop("mesh")
            return
        covariance = np.asarray(state.pose_covariance, dtype=np.float64)[:3, :3]
        wxyz, scale = drawing3d.ellipsoid_instances(covariance[None], ELLIPSOID_SIGMA)
        # at least 2 cm across, so a converged estimate's ellipsoid is still seen around the axes
        scale = np.maximum(scale, 0.01).astype(np.float32)
        position = np.asarray(state.position, dtype=np.float32)[None]
        handle = self._handles.get("mesh")
        if handle is None:
            handle = self.scene.add_batched_meshes_simple(
                f"/{self.key}/mesh",
                *self.sphere,
                batched_wxyzs=wxyz.astype(np.float32),
                batched_positions=position,
                batched_scales=scale,
                batched_colors=np.array([[255, 0, 200]], dtype=np.uint8),  # the planar ellipse's magenta
                lod="off",
                opacity=0.35,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._keep("mesh", handle)
        else:
            handle.batched_wxyzs, handle.batched_positions, handle.batched_scales = (
                wxyz.astype(np.float32),
                position,
                scale,
            )


class EstimatePath3dLayer(Layer):
    """The estimate's path at its own height, when the history carries z (`frame.estimate_z`).

    The planar `TrajectoryLayer` keeps drawing it on the ground; this one draws it where the robot was.
    """

    key = "trajectory3d"
    label = "Estimate path, 3D"
    COLOR = (30, 90, 255)  # the planar estimate path's blue
    MAX_POINTS = 4000
    legend = (((COLOR,), "estimate path"),)

    def offered(self, frame: Frame) -> bool:
        return frame.estimate_z is not None

    def update(self, frame: Frame) -> None:
        path, z = frame.estimate_path, frame.estimate_z
        if z is None or len(path) < 2:
            self._drop("path")
            return
        xyz = np.column_stack([path[:, 1:3], z]).astype(np.float32)
        if len(xyz) > self.MAX_POINTS:
            xyz = xyz[np.linspace(0, len(xyz) - 1, self.MAX_POINTS).astype(np.int64)]
        self._segments("path", np.stack([xyz[:-1], xyz[1:]], axis=1), self.COLOR, thickness=PATH_3D_THICKNESS)

"""Layers that move every frame: particles, the estimate with its uncertainty, the scan, the trajectories.

Each draws fields of `EstimatorState` (or the Session's histories) and nothing else; a backend without
particles simply leaves `state.particles` None and the layer stays empty.

A/B: the `Ghost*` layers are second instances of the particle, estimate and trajectory layers, drawn from B's
frame (`frame.b`) in B_RGB under `/ab/...`; with no B they hold no scene node.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio import drawing
from app.studio.frame import Frame
from app.studio.layers import AXES_RGB, Layer, rgb
from app.studio.marker_size import MapSize, particle_arrow_m, robot_size_m

Z_PARTICLES = 0.02  # m above the map, so they never z-fight with the texture
Z_SCAN = 0.05
Z_PATHS = 0.03
# lime: B's ghost, a colour nothing of A's uses (weights blue-orange-red; paths blue, orange, green)
B_RGB = (140, 210, 0)
B_HEX = "#8cd200"


class ParticleLayer(Layer):
    """Particles as small arrows (position + heading) coloured by weight, one batched mesh.

    KLD sampling changes the particle count at every update, and re-creating the node costs ~1.5 ms
    server-side (viser builds the props anew), so instances are allocated in blocks of CAPACITY_BLOCK and
    the unused ones drawn with scale 0: a count change within the capacity is a plain array update. The mesh is
    a 1 m arrow and each instance's scale its drawn length (`marker_size.particle_arrow_m`, a share of the view),
    so a zoom changes the scales alone.
    """

    key = "particles"
    label = "Particles"
    legend = ((tuple(rgb(c) for c in drawing.WEIGHT_STOPS), "particles and candidates by weight, light to heavy"),)
    CAPACITY_BLOCK = 1024  # instances

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._capacity = 0
        self._map = MapSize()
        self.drawn = 0
        self.arrow_m = particle_arrow_m(None)

    def offered(self, frame: Frame) -> bool:
        return frame.state.particles is not None or "particles" in frame.capabilities

    def shows(self, frame: Frame) -> bool:
        return frame.state.particles is not None

    def update(self, frame: Frame) -> None:
        particles, weights = frame.state.particles, frame.state.weights
        if particles is None or len(particles) == 0:
            self._drop("mesh")
            self._capacity, self.drawn = 0, 0
            return
        if not self.visible:
            return  # hidden: skip the encoding work entirely
        n = len(particles)
        if weights is None or len(weights) != n:
            weights = np.full(n, 1.0 / n)
        handle = self._handles.get("mesh")
        self.arrow_m = particle_arrow_m(self._map.of(frame), frame.view_height_m)
        capacity = (
            self._capacity
            if handle is not None and n <= self._capacity
            else -(-n // self.CAPACITY_BLOCK) * self.CAPACITY_BLOCK
        )
        poses = np.zeros((capacity, 3))
        poses[:n] = particles
        poses[n:] = particles[0]
        positions = np.column_stack([poses[:, :2], np.full(capacity, Z_PARTICLES)]).astype(np.float32)
        wxyzs = drawing.wxyz_from_yaw(poses[:, 2]).astype(np.float32)
        colors = np.zeros((capacity, 3), dtype=np.uint8)
        colors[:n] = self._colors(weights)
        scales = np.zeros(capacity, dtype=np.float32)
        scales[:n] = self.arrow_m
        if handle is None or capacity != self._capacity:
            handle = self.scene.add_batched_meshes_simple(
                f"/{self.key}/mesh",
                *drawing.arrow_mesh(1.0, 0.55),
                batched_wxyzs=wxyzs,
                batched_positions=positions,
                batched_scales=scales,
                batched_colors=colors,
                lod="off",
                side="double",
                material="toon3",  # banded shading keeps the weight colours saturated under the lights
                flat_shading=True,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._keep("mesh", handle)
            self._capacity = capacity
        else:
            handle.batched_positions = positions
            handle.batched_wxyzs = wxyzs
            handle.batched_scales = scales
            handle.batched_colors = colors
        self.drawn = n

    def _colors(self, weights: np.ndarray) -> np.ndarray:
        return drawing.weight_colors(weights)


class EstimateLayer(Layer):
    """The estimate as a robot frame, its 2-sigma position ellipse and the 2-sigma heading wedge."""

    key = "estimate"
    label = "Estimate + 2-sigma"
    ELLIPSE_RGB, WEDGE_RGB = (255, 0, 200), (255, 140, 0)
    ORIGIN_RGB = (236, 236, 0)  # viser's own default
    legend = (
        ((ELLIPSE_RGB,), "2-sigma position"),
        ((WEDGE_RGB,), "2-sigma heading"),
        (AXES_RGB, "robot axes x, y, z"),
    )

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._map = MapSize()

    def shows(self, frame: Frame) -> bool:
        return frame.state.pose is not None

    def update(self, frame: Frame) -> None:
        pose, cov = frame.state.pose, frame.state.covariance
        if pose is None:
            for name in ("frame", "ellipse", "wedge"):
                self._drop(name)
            return
        pose = np.asarray(pose, dtype=float)
        position = np.array([pose[0], pose[1], Z_PATHS])
        wxyz = drawing.wxyz_from_yaw(pose[2])
        size = robot_size_m(self._map.of(frame), frame.view_height_m)
        handle = self._handles.get("frame")
        if handle is None or getattr(self, "_size", None) != size:
            self._drop("frame")
            handle = self._keep(
                "frame",
                self.scene.add_frame(
                    f"/{self.key}/frame",
                    axes_length=size,
                    axes_radius=0.06 * size,
                    origin_radius=0.13 * size,
                    origin_color=self.ORIGIN_RGB,
                ),
            )
            self._size = size
        handle.position, handle.wxyz = position, wxyz
        if cov is None:
            return
        cov = np.asarray(cov, dtype=float)
        ellipse = drawing.closed_segments(drawing.covariance_ellipse(pose[:2], cov[:2, :2]), Z_PATHS)
        wedge = drawing.polyline_segments(drawing.heading_wedge(pose, float(np.sqrt(max(cov[2, 2], 0.0)))), Z_PATHS)
        self._segments("ellipse", ellipse, self.ELLIPSE_RGB, thickness=0.04)
        self._segments("wedge", wedge, self.WEDGE_RGB, thickness=0.04)


SCAN_RGB = (0, 175, 230)  # cyan: apart from the green reference path and the red heavy particles
RAW_SCAN_RGB = (110, 110, 125)  # grey: a scan at the odometry pose, not at an estimate (there is none yet)
RAW_SCAN_LEGEND = "scan at the odometry pose, no pose yet: click where it fits"


class ScanLayer(Layer):
    """The last scan's endpoints at the estimate: misalignment with the walls is visible at a glance.

    Before any pose, the backend's `drawables["raw_scan"]` (endpoints in the odom frame) in grey, drawn with map =
    odom as RViz does: the walls the robot sees, so the user can tell where to click the initial pose.
    """

    key = "scan"
    label = "Scan at estimate"

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._color: tuple[int, int, int] | None = None  # the points' colour: at the estimate, or raw

    def offered(self, frame: Frame) -> bool:
        return frame.state.scan_points is not None or "raw_scan" in frame.state.drawables

    def legend_rows(self, frame: Frame) -> tuple:
        if not self.visible:
            return ()
        if frame.state.scan_points is not None:
            return (((SCAN_RGB,), "scan at the estimate"),)
        if "raw_scan" in frame.state.drawables:
            return (((RAW_SCAN_RGB,), RAW_SCAN_LEGEND),)
        return ()

    def update(self, frame: Frame) -> None:
        points, color = frame.state.scan_points, SCAN_RGB
        if points is None and "raw_scan" in frame.state.drawables:
            points, color = frame.state.drawables["raw_scan"]["points"], RAW_SCAN_RGB
        if points is None or len(points) == 0:
            self._drop("points")
            return
        xyz = np.column_stack([np.asarray(points, dtype=np.float32)[:, :2], np.full(len(points), Z_SCAN, np.float32)])
        handle = self._handles.get("points")
        if handle is None or self._color != color:
            handle = self.scene.add_point_cloud(
                f"/{self.key}/points", xyz, color, point_size=0.06, point_shape="circle", precision="float32"
            )
            self._keep("points", handle)
            self._color = color
        else:
            handle.points = xyz


class TrajectoryLayer(Layer):
    """Estimate (blue), odometry placed in the map (orange), the reference (green), when there is one, and the
    backend's measured track (teal; `drawables["track"]`, e.g. fusion3d's GNSS fixes: the antenna's path)."""

    key = "trajectories"
    label = "Trajectories"
    COLORS = {"estimate": (30, 90, 255), "odometry": (255, 150, 0), "reference": (0, 170, 80), "track": (0, 165, 200)}
    # The measured (GNSS) track is drawn widest and lowest, then the reference, the estimate thinnest and highest, so where
    # they agree (the usual case) all of them stay visible as nested stripes instead of z-fighting (m).
    STYLE = {
        "estimate": (0.03, Z_PATHS + 0.02),
        "odometry": (0.05, Z_PATHS + 0.01),
        "reference": (0.08, Z_PATHS),
        "track": (0.12, Z_PATHS - 0.005),
    }
    MAX_POINTS = 4000  # per path; longer paths are decimated evenly (the browser draws ~12k segments fast)
    MEANINGS = {"estimate": "estimate path", "odometry": "odometry", "reference": "reference", "track": "GNSS track"}

    def legend_rows(self, frame: Frame) -> tuple:
        """The paths the frame has (a log without a reference has no green row)."""
        if not self.visible:
            return ()
        paths = self._paths(frame)
        return tuple(((self.COLORS[name],), self.MEANINGS[name]) for name in self.COLORS if len(paths[name]) >= 2)

    def update(self, frame: Frame) -> None:
        for name, path in self._paths(frame).items():
            if len(path) < 2:
                self._drop(name)
                continue
            if len(path) > self.MAX_POINTS:
                path = path[np.linspace(0, len(path) - 1, self.MAX_POINTS).astype(np.int64)]
            thickness, z = self.STYLE[name]
            self._segments(name, drawing.polyline_segments(path[:, 1:3], z), self.COLORS[name], thickness=thickness)

    def _paths(self, frame: Frame) -> dict[str, np.ndarray]:
        return {
            "estimate": frame.estimate_path,
            "odometry": frame.odometry_path,
            "reference": frame.reference_path,
            "track": track_path(frame.state.drawables.get("track")),
        }


def track_path(track: dict | None) -> np.ndarray:
    """(T, 4) rows t, x, y, yaw (t and yaw 0: not drawn) of a `drawables["track"]`, as the planar paths are."""
    if track is None or len(track["points"]) == 0:
        return np.zeros((0, 4))
    points = np.asarray(track["points"], dtype=float).reshape(-1, 3)
    return np.column_stack([np.zeros(len(points)), points[:, :2], np.zeros(len(points))])


class Ghost:
    """Mixin: the layer drawn from B's frame (`frame.b`); without a B, from an empty frame, so it drops its nodes.

    Offered only while there is a B, and what B draws (no "B: particles" for a B without particles).
    """

    sticky = False
    legend = (((B_RGB,), "B, the second parameter set (A/B)"),)

    def offered(self, frame: Frame) -> bool:
        b = getattr(frame, "b", None)
        return b is not None and super().offered(b)

    def legend_rows(self, frame: Frame) -> tuple:
        return self.legend if self.visible and self.offered(frame) else ()

    def update(self, frame: Frame) -> None:
        b = getattr(frame, "b", None)
        super().update(b if b is not None else Frame())


class GhostParticleLayer(Ghost, ParticleLayer):
    """B's particles, all in B's colour."""

    key = "ab/particles"
    label = "B: particles"

    def _colors(self, weights: np.ndarray) -> np.ndarray:
        return np.tile(np.array(B_RGB, dtype=np.uint8), (len(weights), 1))


class GhostEstimateLayer(Ghost, EstimateLayer):
    """B's estimate, its ellipse and heading wedge in B's colour."""

    key = "ab/estimate"
    label = "B: estimate + 2-sigma"
    ELLIPSE_RGB = WEDGE_RGB = ORIGIN_RGB = B_RGB


class GhostTrajectoryLayer(Ghost, TrajectoryLayer):
    """B's estimated path (B's odometry and reference are A's), above A's so it shows where they differ."""

    key = "ab/trajectories"
    label = "B: trajectory"
    COLORS = {"estimate": B_RGB}
    STYLE = {"estimate": (0.04, Z_PATHS + 0.025)}

    def _paths(self, frame: Frame) -> dict[str, np.ndarray]:
        return {"estimate": frame.estimate_path}

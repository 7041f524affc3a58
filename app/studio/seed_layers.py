"""Layers of where the pose comes from: the initial poses the user posted (click-to-seed) and the global
localization's candidates with their scores and posteriors, drawn from `EstimatorState` and the Session's events.

Split from robot_layers.py, which draws the filter's own state every frame (particles, estimate, scan, paths)."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio import drawing, drawing3d
from app.studio.frame import Frame
from app.studio.layers import Layer, rgb
from app.studio.robot_layers import Z_SCAN


class SeedLayer(Layer):
    """The initial poses the user posted (click-to-seed), as purple arrows."""

    key = "seeds"
    label = "Posted initial poses"
    legend = ((((150, 40, 220),), "initial poses"),)

    def shows(self, frame: Frame) -> bool:
        return bool(frame.seeds)

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._count = -1

    def update(self, frame: Frame) -> None:
        if len(frame.seeds) == self._count:
            return
        self._count = len(frame.seeds)
        if not frame.seeds:
            self._drop("arrows")
            return
        poses = np.array(frame.seeds, dtype=float).reshape(-1, 3)
        vertices, faces = drawing.arrow_mesh(0.9, 0.5)
        handle = self.scene.add_batched_meshes_simple(
            f"/{self.key}/arrows",
            vertices,
            faces,
            batched_wxyzs=drawing.wxyz_from_yaw(poses[:, 2]),
            batched_positions=np.column_stack([poses[:, :2], np.full(len(poses), 0.04)]),
            batched_colors=self.legend[0][0][0],
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        self._keep("arrows", handle)


def candidate_label(index: int, score: float | None, posterior: float | None) -> str:
    """A candidate's label: its rank, its search score and (once verification has begun) its posterior."""
    parts = [f"{index + 1}:"]
    if score is not None:
        parts.append(f"score {score:.2f}")
    if posterior is not None:
        parts.append(f"p {posterior:.2f}")
    return " ".join(parts)


class CandidateLayer(Layer):
    """Global-relocalization candidates: large arrows coloured by posterior (else score), labelled with both."""

    key = "candidates"
    label = "Relocalization candidates"
    ARROW_M = 0.9

    def offered(self, frame: Frame) -> bool:
        if "candidates3d" in frame.state.drawables:
            return False  # a 3D search's: Candidate3dLayer
        searches = "global_localization" in frame.capabilities and frame.map_cloud is None
        return frame.state.candidates is not None or searches

    def shows(self, frame: Frame) -> bool:
        return frame.state.candidates is not None and len(frame.state.candidates) > 0

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._shown: tuple | None = None

    def update(self, frame: Frame) -> None:
        state = frame.state
        candidates = state.candidates
        scores, posteriors = (
            _per_candidate(state.candidate_scores, candidates),
            _per_candidate(state.candidate_posteriors, candidates),
        )
        key = (
            None
            if candidates is None
            else tuple(None if a is None else np.asarray(a).tobytes() for a in (candidates, scores, posteriors))
        )
        if key == self._shown:
            return  # candidates change a few times per search: resend only then
        self._shown = key
        for name in list(self._handles):
            self._drop(name)
        if candidates is None or len(candidates) == 0 or "candidates3d" in state.drawables:
            return  # none, or a 3D search's: Candidate3dLayer draws those at their full pose
        poses = np.asarray(candidates, dtype=float).reshape(-1, 3)
        support = posteriors if posteriors is not None else scores
        values = np.ones(len(poses)) if support is None else support
        handle = self.scene.add_batched_meshes_simple(
            f"/{self.key}/arrows",
            *drawing.arrow_mesh(self.ARROW_M, 0.5 * self.ARROW_M),
            batched_wxyzs=drawing.wxyz_from_yaw(poses[:, 2]),
            batched_positions=np.column_stack([poses[:, :2], np.full(len(poses), Z_SCAN)]),
            batched_colors=drawing.weight_colors(values),
            side="double",
            material="toon3",
            cast_shadow=False,
            receive_shadow=False,
        )
        self._keep("arrows", handle)
        for i, pose in enumerate(poses):
            text = candidate_label(
                i, None if scores is None else scores[i], None if posteriors is None else posteriors[i]
            )
            label = self.scene.add_label(f"/{self.key}/label_{i}", text, position=(pose[0], pose[1], 0.3))
            self._keep(f"label_{i}", label)


def _per_candidate(values: np.ndarray | None, candidates: np.ndarray | None) -> np.ndarray | None:
    """(K,) floats when `values` has one per candidate, else None (e.g. scores of an older search)."""
    if values is None or candidates is None:
        return None
    values = np.asarray(values, dtype=float).reshape(-1)
    return values if len(values) == len(np.asarray(candidates).reshape(-1, 3)) else None


class Candidate3dLayer(Layer):
    """A 3D search's candidates (`drawables["candidates3d"]`: map <- base (K, 4, 4) and posteriors) as axes at
    their full 6-DoF pose, sized by posterior, labelled with rank, fit and posterior; each origin in the
    candidate's palette colour (`drawing.candidate_color`), the colour of its scan in CandidateScanLayer."""

    key = "candidates3d"
    label = "Relocalization candidates, 6-DoF"
    AXES_M = (0.5, 2.0)  # m: the axes' length at posterior 0 and 1
    LABEL_ABOVE_M = 1.0

    def offered(self, frame: Frame) -> bool:
        searches = "global_localization" in frame.capabilities and frame.map_cloud is not None
        return "candidates3d" in frame.state.drawables or searches

    def shows(self, frame: Frame) -> bool:
        return len(frame.state.drawables.get("candidates3d", {}).get("transforms", ())) > 0

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._shown: bytes | None = None

    def update(self, frame: Frame) -> None:
        drawn = frame.state.drawables.get("candidates3d")
        transforms = np.zeros((0, 4, 4)) if drawn is None else np.asarray(drawn["transforms"], float).reshape(-1, 4, 4)
        posteriors = np.zeros(0) if drawn is None else np.asarray(drawn["posteriors"], float).reshape(-1)
        if len(posteriors) != len(transforms):
            posteriors = np.full(len(transforms), 1.0 / max(len(transforms), 1))
        scores = _per_candidate(frame.state.candidate_scores, frame.state.candidates)
        key = b"".join(a.tobytes() for a in (transforms, posteriors) + (() if scores is None else (scores,)))
        if key == self._shown:
            return  # the hypotheses move at each scan of the verification, not every frame
        self._shown = key
        for name in list(self._handles):
            self._drop(name)
        wxyz = drawing3d.wxyz_from_matrices(transforms[:, :3, :3])
        low, high = self.AXES_M
        for i, (t, q, p) in enumerate(zip(transforms, wxyz, posteriors, strict=True)):
            size = low + (high - low) * float(p)
            axes = self.scene.add_frame(f"/{self.key}/axes_{i}", axes_length=size, axes_radius=0.04 + 0.04 * float(p),
                                        origin_radius=0.08 + 0.12 * float(p), origin_color=drawing.candidate_color(i),
                                        wxyz=q, position=t[:3, 3])  # fmt: skip
            self._keep(f"axes_{i}", axes)
            score = None if scores is None or len(scores) != len(transforms) else scores[i]
            text = candidate_label(i, score, float(p))
            label = self.scene.add_label(f"/{self.key}/label_{i}", text, position=t[:3, 3] + [0, 0, self.LABEL_ABOVE_M])
            self._keep(f"label_{i}", label)


class CandidateScanLayer(Layer):
    """A 3D search's last scan (`drawables["candidates3d"]["scan"]`, base frame) put at each candidate's pose, one
    point cloud per candidate in its palette colour, the points larger the higher its posterior: the true pose is
    the one whose scan lies on the map. Offered only when the backend hands a scan over."""

    key = "candidate_scans"
    label = "Relocalization candidates' scans"
    POINT_M = (0.03, 0.15)  # m: the points' size at posterior 0 and 1
    LEGEND_TEXT = "candidate scans by rank 1, 2, ... (the colour of their axes' origin)"

    def offered(self, frame: Frame) -> bool:
        return "scan" in frame.state.drawables.get("candidates3d", {})

    def shows(self, frame: Frame) -> bool:
        drawn = frame.state.drawables.get("candidates3d", {})
        return "scan" in drawn and len(drawn.get("transforms", ())) > 0

    def legend_rows(self, frame: Frame) -> tuple:
        """One row, a swatch per candidate drawn (the palette's first K colours)."""
        if not (self.visible and self.shows(frame)):
            return ()
        count = len(frame.state.drawables["candidates3d"]["transforms"])
        return ((tuple(drawing.candidate_color(i) for i in range(count)), self.LEGEND_TEXT),)

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._shown: bytes | None = None

    def update(self, frame: Frame) -> None:
        drawn = frame.state.drawables.get("candidates3d", {})
        scan = np.asarray(drawn.get("scan", np.zeros((0, 3))), np.float32).reshape(-1, 3)
        transforms = np.asarray(drawn.get("transforms", np.zeros((0, 4, 4))), float).reshape(-1, 4, 4)
        posteriors = np.asarray(drawn.get("posteriors", ()), float).reshape(-1)
        if len(posteriors) != len(transforms):
            posteriors = np.full(len(transforms), 1.0 / max(len(transforms), 1))
        if not len(scan):
            transforms, posteriors = transforms[:0], posteriors[:0]
        key = b"".join(a.tobytes() for a in (scan, transforms, posteriors))
        if key == self._shown:
            return  # a new scan (and moved hypotheses) at each scan the search sees, not every frame
        self._shown = key
        for name in list(self._handles):
            self._drop(name)
        low, high = self.POINT_M
        wxyz = drawing3d.wxyz_from_matrices(transforms[:, :3, :3])
        for i, (t, q, p) in enumerate(zip(transforms, wxyz, posteriors, strict=True)):
            # the scene puts the base-frame scan at the candidate's pose: one copy of the points, K placements
            cloud = self.scene.add_point_cloud(f"/{self.key}/scan_{i}", scan, drawing.candidate_color(i),
                                               point_size=low + (high - low) * float(p), precision="float32", wxyz=q,
                                               position=t[:3, 3])  # fmt: skip
            self._keep(f"scan_{i}", cloud)


class ProjectionLayer(Layer):
    """A 3D search's projection (`drawables["projection"]`): the map's structure in the search's height band, one
    orange square per cell laid on the ground's shape (`drawables["ground"]`'s height under each cell), redrawn
    only when the backend builds a new grid (a table parameter changed) or the ground changes. The ground the
    search may put a candidate on is not drawn: a sheet over the whole map hid the map cloud's height colours,
    and a flat one sank under a raised yard and floated over a pit."""

    key = "projection"
    label = "Global search projection"
    ABOVE_GROUND_M = 0.05  # over the ground under each cell: on it, not in it
    legend = (((rgb(drawing.PROJECTION_RGB),), "search projection: structure in its height band, on the ground"),)

    def offered(self, frame: Frame) -> bool:
        return "projection" in frame.state.drawables

    def __init__(self, server: Any) -> None:
        super().__init__(server)
        self._shown: tuple | None = None

    def update(self, frame: Frame) -> None:
        drawn = frame.state.drawables.get("projection")
        if drawn is None:
            self._shown = None
            self._drop("structure")
            return
        origin = np.asarray(drawn["origin"], dtype=float).reshape(2)
        occupancy, resolution = np.asarray(drawn["occupancy"]), float(drawn["resolution"])
        ground = frame.state.drawables.get("ground")
        surface = () if ground is None else (ground["origin"], np.asarray(ground["cell"]), ground["heights"])
        key = drawing3d.content_key(origin, np.asarray(resolution), occupancy, *surface)
        if key == self._shown:
            return  # the grid is handed over every frame and changes only when rebuilt: resend only then
        self._shown = key
        points = drawing3d.projection_structure(occupancy, origin, resolution, ground, self.ABOVE_GROUND_M)
        points = points[drawing3d.display_subsample(points)]
        handle = self.scene.add_point_cloud(
            f"/{self.key}/structure",
            points,
            drawing.PROJECTION_RGB,
            point_size=resolution,  # squares of one cell: walls read as lines, as in the grid
            point_shape="square",
            point_shading="flat",
            precision="float32",
        )
        self._keep("structure", handle)

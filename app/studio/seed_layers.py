"""Layers of where the pose comes from: the initial poses the user posted (click-to-seed) and the global
localization's candidates with their scores and posteriors, drawn from `EstimatorState` and the Session's events.

Split from robot_layers.py, which draws the filter's own state every frame (particles, estimate, scan, paths)."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio import drawing
from app.studio.frame import Frame
from app.studio.layers import Layer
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
        return frame.state.candidates is not None or "global_localization" in frame.capabilities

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
        if candidates is None or len(candidates) == 0:
            return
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

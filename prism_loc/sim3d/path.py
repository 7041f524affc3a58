"""The true 6-DoF motion: a rounded-rectangle loop driven at ~1 m/s, the body resting on the ground under it.

The loop is lines and circular arcs (exact positions and headings, continuous heading, so the IMU's
finite differences see a clean acceleration), counter-clockwise around the block: east along y = -7 (up
the ramp), north along x = 13 (on the yard), west along y = 7 (down the ramp), south along x = -13. The
speed profile: `stand_still` s at rest (an IMU can be initialised), then a raised-cosine start over
`accel_time` s to `speed`, then constant; with `start_speed` > 0 (and no stand-still) it is already moving at
that speed at t = 0 and before, on the same smooth path (no vibration), and eases to `speed` the same way.

base_link sits on the ground: its origin at z = ground.height(x, y), its z axis along the ground normal,
its x axis the heading projected onto the ground plane (so roll and pitch follow the slope, yaw the path).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.sim3d.world import GROUND, Ground

LOOP_HALF = (13.0, 7.0)  # m, half sizes of the loop's rectangle (x, y)
CORNER_RADIUS = 3.0  # m
START_X = -2.5  # m, on the south straight, heading east, 2.5 m before the ramp


def _segments() -> np.ndarray:
    """(8, 5): start x, start y, start heading (rad), length (m), curvature (1/m), from (-10, -7) heading east."""
    a, b, r = LOOP_HALF[0] - CORNER_RADIUS, LOOP_HALF[1] - CORNER_RADIUS, CORNER_RADIUS
    arc = 0.5 * np.pi * r
    k = 1.0 / r
    return np.array(
        [
            [-a, -LOOP_HALF[1], 0.0, 2 * a, 0.0],
            [a, -LOOP_HALF[1], 0.0, arc, k],
            [LOOP_HALF[0], -b, 0.5 * np.pi, 2 * b, 0.0],
            [LOOP_HALF[0], b, 0.5 * np.pi, arc, k],
            [a, LOOP_HALF[1], np.pi, 2 * a, 0.0],
            [-a, LOOP_HALF[1], np.pi, arc, k],
            [-LOOP_HALF[0], b, 1.5 * np.pi, 2 * b, 0.0],
            [-LOOP_HALF[0], -b, 1.5 * np.pi, arc, k],
        ]
    )


SEGMENTS = _segments()
LOOP_LENGTH = float(SEGMENTS[:, 3].sum())  # m, 56 + 6 pi
_SEGMENT_START = np.concatenate([[0.0], np.cumsum(SEGMENTS[:, 3])[:-1]])


def loop_point(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y (m) and continuous heading (rad) at arc length `s` (m) from (-10, -7); laps add 2 pi to the heading."""
    s = np.asarray(s, dtype=float)
    lap, within = np.divmod(s, LOOP_LENGTH)
    k = np.clip(np.searchsorted(_SEGMENT_START, within, side="right") - 1, 0, len(SEGMENTS) - 1)
    x0, y0, psi0, _length, kappa = SEGMENTS[k].T if s.ndim else SEGMENTS[k]
    u = within - _SEGMENT_START[k]
    psi = psi0 + kappa * u
    curved = kappa > 0
    radius = np.where(curved, 1.0 / np.where(curved, kappa, 1.0), 0.0)
    # An arc: centre at the start point + R * left normal; the point at heading psi is centre + R (sin, -cos).
    cx, cy = x0 - radius * np.sin(psi0), y0 + radius * np.cos(psi0)
    x = np.where(curved, cx + radius * np.sin(psi), x0 + u * np.cos(psi0))
    y = np.where(curved, cy - radius * np.cos(psi), y0 + u * np.sin(psi0))
    return x, y, psi + 2.0 * np.pi * lap


def loop_polyline(step: float = 0.1) -> np.ndarray:
    """(P, 2) the loop's centre line every `step` m, for keeping objects clear of it."""
    x, y, _ = loop_point(np.arange(0.0, LOOP_LENGTH, step))
    return np.stack([x, y], axis=-1)


def body_rotation(yaw: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """(..., 3, 3) base_link in map: z along the ground normal, x the heading projected onto the ground."""
    normal = np.concatenate([-gradient, np.ones(gradient.shape[:-1] + (1,))], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    forward = heading - np.sum(heading * normal, axis=-1, keepdims=True) * normal
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    left = np.cross(normal, forward)
    return np.stack([forward, left, normal], axis=-1)


@dataclass(frozen=True)
class DrivePlan:
    """The speed profile along the loop, on a ground."""

    speed: float = 1.0  # m/s, cruising; the corners (3 m radius) turn at speed / 3 rad/s
    stand_still: float = 1.0  # s at rest at the start
    accel_time: float = 1.0  # s of the raised-cosine change from start_speed to speed
    start_arc: float = START_X - (-(LOOP_HALF[0] - CORNER_RADIUS))  # m along the loop from (-10, -7)
    start_speed: float = 0.0  # m/s at t = 0: above 0 the drive starts in motion (with stand_still 0)
    ground: Ground = GROUND

    def arc_length(self, t: np.ndarray) -> np.ndarray:
        """(...) m driven by time t (s from the start): the integral of the speed profile, v0 + (v - v0) times a
        raised cosine from 0 to 1 over accel_time, then v."""
        tau = np.asarray(t, dtype=float) - self.stand_still
        ta, v, v0 = self.accel_time, self.speed, self.start_speed
        within = np.clip(tau, 0.0, ta)
        ramp = 0.5 * (v - v0) * (within - ta / np.pi * np.sin(np.pi * within / ta))
        if v0:  # in motion before t = 0 too (the IMU's finite differences look there); skipped at rest, so the
            ramp = ramp + v0 * np.minimum(tau, ta)  # default drive's floats are what they always were
        return ramp + v * np.maximum(tau - ta, 0.0)

    def planar(self, t: np.ndarray) -> np.ndarray:
        """(..., 3) x, y, continuous yaw of base_link at t."""
        return np.stack(loop_point(self.start_arc + self.arc_length(t)), axis=-1)

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position (..., 3) m, rotation (..., 3, 3)) of base_link in map at t (s from the start)."""
        x, y, yaw = np.moveaxis(self.planar(t), -1, 0)
        rotation = body_rotation(yaw, self.ground.gradient(x, y))
        return np.stack([x, y, self.ground.height(x, y)], axis=-1), rotation

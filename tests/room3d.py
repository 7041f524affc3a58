"""A hand-built 3D room for the global search's cheap tests (tests/test_global3d.py, the studio's progress test)."""

from __future__ import annotations

import numpy as np


def room(rng: np.random.Generator) -> np.ndarray:
    """(N, 3) a 10 m x 8 m room: a floor at z = 0, 3 m walls, a pillar at (7, 2); 5 cm grid points, 1 mm noise."""
    g = np.arange(0.0, 10.0, 0.05)
    h = np.arange(0.0, 8.0, 0.05)
    z = np.arange(0.0, 3.0, 0.05)
    floor = np.stack(np.meshgrid(g, h), -1).reshape(-1, 2)
    floor = np.column_stack([floor, np.zeros(len(floor))])
    walls = [np.stack(np.meshgrid(g, z), -1).reshape(-1, 2)]
    south = np.column_stack([walls[0][:, 0], np.zeros(len(walls[0])), walls[0][:, 1]])
    north = south + [0.0, 8.0, 0.0]
    wz = np.stack(np.meshgrid(h, z), -1).reshape(-1, 2)
    west = np.column_stack([np.zeros(len(wz)), wz[:, 0], wz[:, 1]])
    east = west + [10.0, 0.0, 0.0]
    a = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)
    pillar = np.stack(np.meshgrid(a, z), -1).reshape(-1, 2)
    pillar = np.column_stack([7.0 + 0.2 * np.cos(pillar[:, 0]), 2.0 + 0.2 * np.sin(pillar[:, 0]), pillar[:, 1]])
    points = np.vstack([floor, south, north, west, east, pillar])
    return points + rng.normal(0.0, 0.001, points.shape)

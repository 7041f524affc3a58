"""3D global localization between two identical buildings (issue 21): undecided while the scans see one building
alone, committed to the right one once the drive brings in what tells them apart.

The world is synthetic, not ray cast, so the test stays cheap (~2 s): two identical 10 m x 8 m buildings 30 m apart
(3 m walls, a door in the west wall, a pillar inside) on one floor, and a 12 m wall 9 m west of building A only.
A scan is the map's points within 9 m of the sensor (no occlusion), with 5 mm noise, taken from exact odometry on
a drive from inside A out through its door towards that wall. The world sits mid-voxel (SHIFT): walls on the NDT
voxels' boundaries would split their points between voxels by the noise alone, and give one twin a better fit.
"""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.global3d.global_localizer import GlobalLocalizer3d
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt3d.ground import GroundGrid

RANGE = 9.0  # m, the scans' reach
SHIFT = np.array([0.5, 0.5, 0.5])  # m, the world off the 1 m NDT voxels' boundaries
TELL_X = -9.0  # m, the wall west of building A only
SENSOR = np.array([0.0, 0.0, 1.0])  # in base_link, which stands on the floor


def _sheet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack(np.meshgrid(a, b), -1).reshape(-1, 2)


def _building(x0: float) -> np.ndarray:
    g, h, z = np.arange(0, 10, 0.1), np.arange(0, 8, 0.1), np.arange(0, 3, 0.1)
    wx, wy = _sheet(g, z), _sheet(h, z)
    south = np.column_stack([wx[:, 0], np.zeros(len(wx)), wx[:, 1]])
    west = np.column_stack([np.zeros(len(wy)), wy[:, 0], wy[:, 1]])
    west = west[(west[:, 1] < 3) | (west[:, 1] > 5)]  # the door, y 3 .. 5 m
    a = _sheet(np.linspace(0, 2 * np.pi, 24, endpoint=False), z)
    pillar = np.column_stack([7 + 0.3 * np.cos(a[:, 0]), 2 + 0.3 * np.sin(a[:, 0]), a[:, 1]])
    return np.vstack([south, south + [0, 8, 0], west, west * [0, 1, 1] + [10, 0, 0], pillar]) + [x0, 0, 0]


def _world(rng: np.random.Generator) -> np.ndarray:
    floor = _sheet(np.arange(-20, 50, 0.25), np.arange(-6, 14, 0.25))
    tz = _sheet(np.arange(-2, 10, 0.1), np.arange(0, 3, 0.1))
    tell = np.column_stack([np.full(len(tz), TELL_X), tz[:, 0], tz[:, 1]])
    world = np.vstack([np.column_stack([floor, np.zeros(len(floor))]), _building(0.0), _building(30.0), tell])
    return world + rng.normal(0.0, 0.005, world.shape)


# 2 and 5: the twins' fits differ most (~7 s each: in the slow stage)
@pytest.mark.parametrize("seed", [0, pytest.param(2, marks=pytest.mark.slow), pytest.param(5, marks=pytest.mark.slow)])
def test_two_identical_buildings_stay_undecided_until_the_drive_sees_what_differs(seed):
    rng = np.random.default_rng(seed)
    world = _world(rng)
    mapped = world + SHIFT
    loc = GlobalLocalizer3d(
        Relocalization3dParams(), mapped, GroundGrid.build(mapped, 0.5), NdtVoxelMap.build(mapped, 1.0)
    )
    loc.start(0.0)
    undecided = 0
    for k in range(60):  # 0.25 m a scan westwards from (4, 4): out of the door at x = 0, the tell in range at -0.5
        x = 4.0 - 0.25 * k
        relative = world - [x, 4.0, SENSOR[2]]
        scan = relative[np.linalg.norm(relative, axis=1) < RANGE] + SENSOR
        odom = np.eye(4)
        odom[0, 3] = x
        status = loc.add_scan(0.1 * k, scan, SENSOR, odom, rng)
        truth = SHIFT[:2] + [x, 4.0]
        if x > TELL_X + RANGE:  # the tell out of reach: the twins' scans are the same
            # no commit: each building's NDT voxels hold their own survey noise, so the same scan fits one twin
            # 0.3-1 % better (3-4 of 400 points' worth) at the exact poses, on every scan alike; summed over 8 counted
            # scans that bias alone takes one twin to 0.61-0.86 (world seeds 0-5, the wrong one on seed 5), below
            # the commit posterior (reloc3d_evidence_memory in docs/performance.md: why the evidence is summed)
            assert status != "committed" and loc.posteriors.max() < 0.95, (x, status, loc.posteriors)
            best = loc.transforms[np.argsort(-loc.posteriors)[:2], :2, 3]
            if status.startswith("verifying"):
                # both buildings held, the posterior between them: 30 m apart, one of them at the truth
                assert abs(abs(best[0, 0] - best[1, 0]) - 30.0) < 0.3 and abs(best[0, 1] - best[1, 1]) < 0.3
                assert min(np.hypot(*(b - truth)) for b in best) < 0.3
                undecided += 1
        elif status == "committed":
            break
    assert undecided >= 8  # scans verifying undecided (every other one counted), past bbs_verify_scans (4)
    assert status == "committed" and x >= TELL_X + RANGE - 1.5  # within 1.5 m of the tell coming into reach
    committed = loc.committed_transform
    assert np.hypot(*(committed[:2, 3] - truth)) < 0.3
    assert abs(np.arctan2(committed[1, 0], committed[0, 0])) < 0.05

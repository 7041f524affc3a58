"""The update gate (nav2 shouldUpdateFilter) and the resample interval."""

from __future__ import annotations

import numpy as np

from prism_loc.mcl.policies import EveryN, moved_enough


def test_update_gate_and_every_n():
    old = np.array([1.0, 1.0, 0.0])
    assert not moved_enough(old, old + [0.2, 0.2, 0.1], 0.25, 0.2)  # per axis, as nav2: 0.2 < 0.25
    assert moved_enough(old, old + [0.0, -0.3, 0.0], 0.25, 0.2)
    assert moved_enough(np.array([0, 0, 3.1]), np.array([0, 0, -3.1]), 0.25, 0.05)  # 0.083 rad across +-pi
    every = EveryN()
    assert [every(3) for _ in range(6)] == [False, False, True, False, False, True]

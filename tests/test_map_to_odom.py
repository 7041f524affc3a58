"""Each backend's `map_to_odom()` (the replay asks for it after every update instead of a whole `state()`, issue
22) is `state().map_to_odom` exactly, a copy; an estimator without it falls back to its state's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prism_loc.backend import EstimatorState, published_map_to_odom
from prism_loc.replay.open_session import open_session

ROOT = Path(__file__).resolve().parents[1]
SAMPLE2D, SAMPLE3D = ROOT / "maps" / "sample", ROOT / "maps" / "sample3d"
CASES = {
    "laser2d": dict(log_path=SAMPLE2D / "drive.mcap", map_path=SAMPLE2D / "map.yaml"),
    "ndt3d": dict(log_path=SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd"),
    "fusion3d": dict(
        log_path=SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd", params_path=SAMPLE3D / "fusion3d.yaml"
    ),
    "lidar3d": dict(log_path=SAMPLE3D / "drive.mcap", map_path=SAMPLE3D / "map.pcd"),
}
UPDATES = 5


@pytest.mark.parametrize("backend", list(CASES))
def test_map_to_odom_is_the_states_after_every_update(backend):
    session = open_session(backend=backend, **CASES[backend])
    estimator = session.estimator
    assert estimator.map_to_odom() is None and estimator.state().map_to_odom is None  # before any pose
    compared = 0
    while compared < UPDATES and (result := session.step()) is not None:
        if result.update is None:
            continue
        cheap, full = estimator.map_to_odom(), estimator.state().map_to_odom
        assert cheap is not None and cheap.shape == (3,)
        np.testing.assert_array_equal(cheap, full)  # bit for bit: the outputs stay byte-identical
        cheap[:] = np.nan  # a copy: the caller may keep or change it
        np.testing.assert_array_equal(estimator.map_to_odom(), full)
        compared += 1
    assert compared == UPDATES


class _StateOnly:
    def state(self) -> EstimatorState:
        return EstimatorState(map_to_odom=np.array([1.0, 2.0, 0.5]))


def test_an_estimator_without_map_to_odom_is_asked_for_its_state():
    np.testing.assert_array_equal(published_map_to_odom(_StateOnly()), [1.0, 2.0, 0.5])
    assert published_map_to_odom(type("NoPose", (), {"state": lambda self: EstimatorState()})()) is None

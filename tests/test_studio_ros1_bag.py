"""The studio on a real ROS 1 bag (issue 18: "the studio opens it"): the first 60 s of the Intel Research Lab log.

`intel_raw.bag` (../shared/data/intel-lab-carmen) is a CARMEN log converted to ROS 1: LaserScan on /scan, Odometry
and /tf at 10 Hz, a latched /tf_static, GMapping-corrected poses on /ground_truth, bz2 chunks, stamps from Dec
2000. The slice (tests/real_data/ros1_slice.py) keeps its connections and message bytes: 306 scans, 598 odometry
messages and 13 reference poses, the first at 32.9 s. No browser: a real viser server and Studio, driven the way
the page drives it (tests/test_studio_app.py); tests/browser drives the same studio in chromium on the sample.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser
from polling import wait_until
from real_data.ros1_slice import slice_ros1_bag

from app.studio.studio import Source, Studio
from prism_loc.geometry import wrap_angle

INTEL = "intel-lab-carmen"
SLICE_S = 60.0  # s of the log kept
REPLAY_TIMEOUT_S = 300.0  # a bound on a loaded 2-core machine, not a pace


@pytest.fixture(scope="module")
def intel_studio(shared_data, tmp_path_factory):
    log = slice_ros1_bag(shared_data / INTEL / "intel_raw.bag", tmp_path_factory.mktemp("intel") / "slice.bag", SLICE_S)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    source = Source(log_path=str(log), map_path=str(shared_data / INTEL / "maps/intel_corrected_map.yaml"))
    studio = Studio(server, source).start()
    studio.open(source).result(REPLAY_TIMEOUT_S)
    yield studio
    studio.close()
    server.stop()


def test_the_studio_opens_plays_and_seeks_the_intel_lab_bag(intel_studio):
    studio = intel_studio
    call = studio.controller.call
    topics, shape, start, duration = call(lambda s: (dict(s.topics), s.grid.data.shape, s.start, s.duration))
    # the roles found by type in a ROS 1 bag; the map (814 x 760 cells at 0.05 m) from its Nav2 yaml
    assert (topics["scan"], topics["odom"], topics["reference"]) == ("/scan", "/odom", "/ground_truth")
    assert shape == (760, 814)
    assert duration == pytest.approx(59.81, abs=0.01)  # the slice's first to last message (`info`)
    # Seed at the first reference pose, at its stamp, as a click on the map does
    call(lambda s: s.seek(s.start + 33.0))
    reference = call(lambda s: s.reference_path())
    assert len(reference) == 1  # (0.600, -0.032, -0.355) at 32.9 s (the README)
    np.testing.assert_allclose(reference[0, 1:], [0.600, -0.032, -0.355], atol=1e-3)
    call(lambda s: s.post_initial_pose(reference[0, 1:], np.diag([0.1, 0.1, 0.05]) ** 2, reference[0, 0]))
    # Play to the end of the slice, as fast as the replay goes
    studio.controller.speed = math.inf
    studio.controller.playing = True
    wait_until(lambda: call(lambda s: s.time) >= start + duration - 0.5, timeout=REPLAY_TIMEOUT_S, what="the slice")
    studio.controller.playing = False
    played = call(lambda s: (s.estimator.state().pose.copy(), s.time))
    reference = call(lambda s: s.reference_path())
    assert len(reference) == 13
    # The filter tracks the SLAM reference: within 0.15 m and 0.1 rad at its last pose (56.8 s)
    at = call(lambda s: s.pose_at(reference[-1, 0]))
    assert np.hypot(*(at[:2] - reference[-1, 1:3])) < 0.15, (at, reference[-1])
    assert abs(wrap_angle(at[2] - reference[-1, 3])) < 0.1, (at, reference[-1])
    # Seek back before the seed and forward again: the estimate played to, bit for bit
    for offset in (20.0, played[1] - start):
        studio.controller.seek(start + offset)
        wait_until(lambda o=offset: call(lambda s: s.time) == start + o, timeout=REPLAY_TIMEOUT_S, what="seek")
    np.testing.assert_array_equal(call(lambda s: s.estimator.state().pose), played[0])

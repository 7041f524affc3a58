"""laser2d on the real logs of ../shared/data (issue 18): our defaults beside nav2's model, from the same start.

For each log (prism_loc/evaluation/real_logs.py says where each starts and why) the position and yaw errors
against its reference at every scan where there is one (the Neato's ceiling-AprilTag /map_pose, the Intel Lab's
SLAM-corrected poses), and for every log the share of each scan's endpoints within 0.10 m of a wall at the pose
the TF tree gives for that scan. The issue's rule: our mean error and p10 share no worse than nav2_amcl's
`likelihood_field` with nav2's defaults, our max error no worse by more than 2 cm. The suite runs a window of
the long logs (the Neato's first 45 s of the 78 s, the Intel Lab's first 120 s of 45 min); the whole of every
log is `benchmarks/laser2d_real_logs.py`, whose table is in the README.
"""

from __future__ import annotations

import numpy as np
import pytest

from prism_loc.evaluation.real_logs import REAL_LOGS, RealLogResult, nav2_model, reference_scan_errors, run_real_log
from prism_loc.evaluation.scan_alignment import LaserEndpoints, WallDistance, scan_alignment
from prism_loc.laser2d import Laser2dParams
from prism_loc.maps.occupancy import OccupancyGrid

MAX_WORSE = 0.02  # m: our max error may exceed nav2's by this much (issue 18)
# s after the start pose replayed in the suite (None: the whole log); the whole of each in the benchmark
WINDOWS = {"neato-ac109-a": 45.0, "intel-lab": 120.0, "turtlebot4-take2": None, "turtlebot4-take1": None}
_RUNS: dict[tuple[str, str], RealLogResult] = {}


def run(shared_data, name: str, model: str) -> RealLogResult:
    """Our defaults ("ours") or nav2's model ("nav2") on the log's window, once per session."""
    key = (name, model)
    if key not in _RUNS:
        params = Laser2dParams() if model == "ours" else nav2_model()
        _RUNS[key] = run_real_log(shared_data, REAL_LOGS[name], params, until=WINDOWS[name])
    return _RUNS[key]


def test_alignment_counts_the_endpoints_within_10_cm_of_a_wall():
    # A 2 m x 2 m map at 0.05 m with one occupied column of cells at x = 1.0-1.05 m (cell centre 1.025 m).
    data = np.zeros((40, 40), dtype=np.int8)
    data[:, 20] = 100
    grid = OccupancyGrid(data, 0.05, np.array([0.0, 0.0, 0.0]))
    walls = WallDistance(grid)
    # Scan 0, seen from (0.5, 1.0, 0): endpoints 0.525 m ahead (in the wall's cell: 0), 0.475 (the cell before it:
    # 0.05 m, centre to centre), 0.4 (two cells before: 0.10 m, not under 0.10) and 5.0 (off the map): 2 of 4 near.
    # Scan 1, seen from (1.025, 0.5, pi/2): the same two points land along the wall: 2 of 2.
    points = np.array([[0.525, 0.0], [0.475, 0.0], [0.4, 0.0], [5.0, 0.0], [0.3, 0.0], [0.5, 0.0]])
    endpoints = LaserEndpoints(np.array([10.0, 11.0]), points, np.array([0, 4, 6]))
    poses = np.array([[0.5, 1.0, 0.0], [1.025, 0.5, np.pi / 2], [0.0, 0.0, 0.0]])
    stamps, share = scan_alignment(walls, endpoints, np.array([10.0, 11.0, 12.0]), poses)
    np.testing.assert_array_equal(stamps, [10.0, 11.0])  # 12.0 is no scan's stamp: left out
    np.testing.assert_allclose(share, [0.5, 1.0])


def test_errors_at_the_reference_scans_take_the_reference_pose_stamped_with_the_scan_and_nothing_between():
    stamps = np.array([1.0, 2.0, 2.0000004, 3.0])  # a row 0.4 us after 2.0: the first row at that stamp is taken
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 0.0], [3.0, 4.0, 0.0]])
    # at 2.0 the pose (1, 1): 1 m from (1, 0); 2.5 is no row's stamp (interpolating would give 2.5 m there): left out;
    # 3.0000005 is within SAME_STAMP (1 us) of 3.0: (0, 0) against (3, 4), 5 m; 9.0 is after the trajectory
    reference = np.array([[2.0, 1.0, 1.0, 0.0], [2.5, 0.0, 0.0, 0.0], [3.0000005, 0.0, 0.0, 0.0], [9.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(reference_scan_errors(stamps, poses, reference), [1.0, 5.0])
    assert len(reference_scan_errors(np.zeros(0), np.zeros((0, 3)), reference)) == 0


@pytest.mark.parametrize("name", list(WINDOWS))
def test_our_defaults_are_no_worse_than_nav2s_model(shared_data, name):
    ours, nav2 = run(shared_data, name, "ours").summary(), run(shared_data, name, "nav2").summary()
    report = f"{name}: ours {ours}\nnav2 {nav2}"
    print(report)
    assert ours["scans"] >= 0.9 * nav2["scans"] > 0, report  # the same scans judged
    assert ours["alignment_p10"] >= nav2["alignment_p10"], report
    if REAL_LOGS[name].reference_topic:
        assert ours["matched"] > 20, report
        assert ours["position_mean_m"] <= nav2["position_mean_m"], report
        assert ours["position_max_m"] <= nav2["position_max_m"] + MAX_WORSE, report
    if name == "intel-lab":  # its reference poses are stamped with their scans' stamps (the Neato's /map_pose is not)
        assert ours["reference_scans"] == nav2["reference_scans"] > 20, report
        assert ours["reference_scans_mean_m"] <= nav2["reference_scans_mean_m"], report

"""laser2d on a real robot: the Olin TurtleBot 4 drive (../shared/data/olin-mac-turtlebot4, README there).

There is no reference trajectory, so the measure is how well the scan fits the map: the fraction of the used scan
endpoints, drawn at the estimate, that lie within 0.1 m of an occupied cell. The log's odometry happens to start
aligned with the map (mac_1st_floor_9_23), so odometry alone is the baseline: it slips (the README: about 0.5 near
15 s and 0.7 near 36-41 s). The filter starts from the first odometry pose with RViz's covariance and must do at
least as well as odometry at nearly every update. With nav2's 0.25 m / 0.2 rad gate (43 updates) it never fell more
than 0.02 below (seeds 0 and 1; median 0.95-0.97 against odometry's 0.83, worst 0.72 against 0.37). With an update
at every scan that moved (issue 18's default, 256 updates, seed 0) it falls more than 0.05 below at 12 of them, by
up to 0.12 (at 24-30 s and 42-45 s, where odometry alone happens to fit at 0.80-0.99); median 0.950 against 0.904,
worst 0.600 (at 35.1 s, odometry 0.321). Those are instants the gate never sampled: judged at every scan with every
beam (tests/test_laser2d_real_logs.py) the same windows fit better than with the gate (README "laser2d on real
logs", the dips table).
"""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import compose, inverse, transform_points, yaw_from_quaternion
from prism_loc.io.log_reader import open_log
from prism_loc.io.replay import Replay
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams
from prism_loc.laser2d.likelihood_field import obstacle_distance
from prism_loc.maps.nav2_yaml import load_map_yaml
from prism_loc.messages import LaserScan, Odometry, TFMessage

RVIZ_COVARIANCE = np.diag([0.5**2, 0.5**2, (np.pi / 12) ** 2])
NEAR_WALL = 0.1  # m


def test_olin_turtlebot4_scans_fit_the_map_at_least_as_well_as_odometry(shared_data):
    folder = shared_data / "olin-mac-turtlebot4"
    grid = load_map_yaml(folder / "mac_1st_floor_9_23.yaml")
    distance = obstacle_distance(grid, 1.0)

    def fit(points: np.ndarray) -> float:
        rc = grid.world_to_cell(points)
        inside = grid.contains(rc)
        d = np.full(len(rc), 1.0)
        d[inside] = distance[rc[inside, 0], rc[inside, 1]]
        return float(np.mean(d < NEAR_WALL))

    loc = Laser2dLocalizer(Laser2dParams(), grid, seed=0)
    ours, odometry_only = [], []
    for item in Replay(open_log(folder / "macfirst_floor_take_2.mcap"), ["/tf_static", "/tf", "/odom", "/scan"]):
        msg = item.msg
        if isinstance(msg, TFMessage):
            for transform in msg.transforms:
                loc.add_transform(transform, msg.static)
        elif isinstance(msg, Odometry):
            loc.add_odometry(msg)
            if not loc.state().initialized:
                pose = np.array([msg.position[0], msg.position[1], yaw_from_quaternion(msg.orientation)])
                loc.set_initial_pose(msg.stamp, pose, RVIZ_COVARIANCE)
        elif isinstance(msg, LaserScan) and loc.add_scan(msg) is not None:
            state = loc.state()
            ours.append(fit(state.scan_points))
            # The same endpoints moved from the estimate to the odometry pose taken as the map pose.
            odom = loc.tf.lookup_pose2d("odom", "base_link", msg.stamp, 1.0)
            odometry_only.append(fit(transform_points(compose(odom, inverse(state.pose)), state.scan_points)))
    ours, odometry_only = np.array(ours), np.array(odometry_only)
    report = (
        f"{len(ours)} updates; fit median {np.median(ours):.3f} (odometry {np.median(odometry_only):.3f}), "
        f"worst {ours.min():.3f} (odometry {odometry_only.min():.3f})"
    )
    assert len(ours) >= 200, report  # 357 scans, 256 of them moved (nav2's gate passes 43)
    assert np.mean(ours >= odometry_only - 0.05) >= 0.9, report  # 244 of 256 measured
    assert np.median(ours) >= 0.9 and ours.min() >= 0.55, report  # 0.950 and 0.600 measured

"""Before any pose each 3D backend hands over its last cloud as received (`drawables["raw_cloud"]`), in the odom
frame when TF has odom -> base_link (as RViz draws with no map -> odom), else at base_link or the sensor on the
origin, so the user sees where to click; with a pose it is gone and the scored cloud is drawn instead.

On the synthetic world of tests/ndt3d_world.py: one 16 x 720 sweep (10,916 returns, misses dropped), the lidar
0.5 m up and 0.1 m ahead of base_link with no rotation, so every expected point is the sweep's own plus a shift and
a yaw, computed here independently of the TF buffer.
"""

from __future__ import annotations

import numpy as np
import pytest
from ndt3d_world import MOUNT, lidar_sweep, mount_transform, sample_map, trajectory

from prism_loc.cloud.raw_view import raw_cloud
from prism_loc.fusion3d.localizer import Fusion3dLocalizer
from prism_loc.fusion3d.params import Fusion3dParams
from prism_loc.geometry import quaternion_from_rpy
from prism_loc.lidar3d import Lidar3dLocalizer, Lidar3dParams
from prism_loc.messages import Imu, Odometry, Transform
from prism_loc.ndt3d import Ndt3dLocalizer, Ndt3dParams
from prism_loc.tf_buffer import TfBuffer

ODOM = np.array([1.5, -0.5, 0.4])  # x y yaw of base_link in odom at the sweep: the odometry's, not the truth
STAMP = 0.1  # s, the sweep's


@pytest.fixture(scope="module")
def world_map() -> np.ndarray:
    return sample_map(20.0, np.random.default_rng(1))  # ~11,000 points: enough for the maps, cheap to build


@pytest.fixture(scope="module")
def sweep():
    return lidar_sweep(STAMP, np.random.default_rng(0))


def in_odom(xyz: np.ndarray) -> np.ndarray:
    """The lidar's points in odom: + MOUNT into base_link, then base_link's planar pose ODOM."""
    base = np.asarray(xyz, dtype=float) + MOUNT
    c, s = np.cos(ODOM[2]), np.sin(ODOM[2])
    return np.column_stack(
        [c * base[:, 0] - s * base[:, 1] + ODOM[0], s * base[:, 0] + c * base[:, 1] + ODOM[1], base[:, 2]]
    )


def odom_transform(stamp: float) -> Transform:
    return Transform(stamp, "odom", "base_link", np.array([ODOM[0], ODOM[1], 0.0]), quaternion_from_rpy(0, 0, ODOM[2]))


def odometry(stamp: float) -> Odometry:
    t = odom_transform(stamp)
    return Odometry(
        stamp=stamp, frame_id="odom", child_frame_id="base_link", position=t.translation, orientation=t.rotation,
        pose_covariance=np.zeros((6, 6)), linear_velocity=np.zeros(3), angular_velocity=np.zeros(3),
        twist_covariance=np.zeros((6, 6)),
    )  # fmt: skip


def test_the_raw_cloud_keeps_every_return_up_to_its_bound_in_an_even_stride_and_drops_no_returns(sweep):
    cloud = sweep.cloud
    xyz = cloud.xyz.copy()
    xyz[:10] = 0.0  # a driver's "no return" at the origin
    xyz[10:15, 1] = np.nan
    cloud = type(cloud)(stamp=cloud.stamp, frame_id=cloud.frame_id, xyz=xyz, time=cloud.time)
    tf = TfBuffer()
    whole = raw_cloud(cloud, tf, ("odom", "base_link"), 0.1)
    assert whole["frame"] == "lidar"  # TF knows nothing: the sensor at the origin
    assert len(whole["points"]) == len(xyz) - 15 and whole["points"].dtype == np.float32
    np.testing.assert_array_equal(whole["points"], xyz[15:])
    bounded = raw_cloud(cloud, tf, ("odom",), 0.1, max_points=1000)
    assert len(bounded["points"]) == 1000
    # every (len / 1000)-th return, first included: 10.9 apart on average, so consecutive picks 10 or 11 apart
    picked = np.flatnonzero(np.isin(xyz[:, 0], bounded["points"][:, 0]))
    assert picked[0] == 15 and set(np.diff(picked)) <= {10, 11}


def test_ndt3d_before_a_pose_draws_the_cloud_in_odom_and_after_one_its_scored_cloud(world_map, sweep):
    loc = Ndt3dLocalizer(Ndt3dParams(), world_map, seed=0)
    loc.add_transform(mount_transform(), static=True)
    loc.add_odometry(odometry(STAMP))
    rng_before = loc.rng.bit_generator.state
    assert loc.add_point_cloud(sweep.cloud) is None  # waiting for a pose
    assert loc.rng.bit_generator.state == rng_before  # a drawing aid: the filter's random stream is untouched
    raw = loc.state().drawables["raw_cloud"]
    assert raw["frame"] == "odom" and len(raw["points"]) == len(sweep.cloud.xyz) == 10_916
    np.testing.assert_allclose(raw["points"], in_odom(sweep.cloud.xyz), atol=1e-4)  # float32 of ~20 m

    loc.set_initial_pose(None, trajectory(np.array([STAMP]))[0], np.diag([0.01, 0.01, 0.003]))
    assert loc.add_point_cloud(sweep.cloud) is not None  # forced: the first cloud after a pose
    drawables = loc.state().drawables
    assert "raw_cloud" not in drawables and len(drawables["cloud"]["points"]) > 100


def test_lidar3d_without_odometry_draws_the_cloud_at_base_link_on_the_origin_and_in_odom_with_it(world_map, sweep):
    loc = Lidar3dLocalizer(Lidar3dParams(), world_map)
    loc.add_point_cloud(sweep.cloud)
    raw = loc.state().drawables["raw_cloud"]  # no TF at all: at the sensor's origin
    assert raw["frame"] == "lidar"
    np.testing.assert_array_equal(raw["points"], sweep.cloud.xyz)
    loc.add_transform(mount_transform(), static=True)
    loc.add_point_cloud(sweep.cloud)
    raw = loc.state().drawables["raw_cloud"]  # the mount: base_link on the origin, the points 0.5 m up
    assert raw["frame"] == "base_link" and len(raw["points"]) == 10_916
    np.testing.assert_allclose(raw["points"], sweep.cloud.xyz + MOUNT, atol=1e-5)
    loc.add_transform(odom_transform(STAMP), static=False)
    loc.add_point_cloud(sweep.cloud)
    raw = loc.state().drawables["raw_cloud"]
    assert raw["frame"] == "odom"
    np.testing.assert_allclose(raw["points"], in_odom(sweep.cloud.xyz), atol=1e-4)
    loc.set_initial_pose(None, trajectory(np.array([STAMP]))[0], np.diag([0.01, 0.01, 0.003]))
    assert "raw_cloud" not in loc.state().drawables


def test_fusion3d_before_its_start_draws_the_cloud_in_odom_and_not_once_started(world_map, sweep):
    loc = Fusion3dLocalizer(Fusion3dParams(), world_map)
    loc.add_transform(mount_transform(), static=True)
    loc.add_transform(Transform(0.0, "base_link", "imu", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), static=True)
    loc.add_transform(odom_transform(STAMP), static=False)
    loc.add_point_cloud(sweep.cloud)
    state = loc.state()
    assert not state.initialized
    raw = state.drawables["raw_cloud"]
    assert raw["frame"] == "odom" and len(raw["points"]) == 10_916
    np.testing.assert_allclose(raw["points"], in_odom(sweep.cloud.xyz), atol=1e-4)
    # started: a pose, then still_window (1 s) of the IMU at rest gives roll, pitch and the gyro bias
    loc.set_initial_pose(None, trajectory(np.array([STAMP]))[0], np.eye(3))
    for k in range(120):
        loc.add_imu(
            Imu(STAMP + 0.01 * k, "imu", np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.array([0, 0, 9.80665]))
        )
    state = loc.state()
    assert state.initialized and "raw_cloud" not in state.drawables

"""3D global localization (issue 21): the floor levelling, the projection, one scan's search on a matrix world, and
ndt3d, lidar3d and fusion3d started with no pose on a short drive (`open_session(..., global_localization=True)`, as
`evaluate --global`); lidar3d and fusion3d also lost after a wrong seed and recovered.

The world is the 3D matrix's "at_rest" (seed 11: a 40 m x 32 m loop with a ramp to a raised yard, 16 rings) cut to
7 s (fusion3d's without GNSS: 9 s with an outage over all of it), built once per module (~5 s each); the search's
targets are the issue's (the right pose within 0.3 m / 0.05 rad). The twin buildings are test_global3d_twins.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from room3d import room as _room

from prism_loc.global3d.levelling import level_scan, rotation_between
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.global3d.projection import project_map, project_scan
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt3d.ground import GroundGrid

RIGHT_POSITION, RIGHT_YAW = 0.3, 0.05  # m, rad (issue 21)


def _committed(session):
    """(metrics, relocalization) after the run, the search committed to the right pose (issue 21's 0.3 m / 0.05 rad;
    metrics from 0.5 s after the commit)."""
    from prism_loc.evaluation.session_metrics import session_metrics

    metrics = session_metrics(session, settle_time=0.5)
    reloc = metrics["relocalization"]
    check = reloc["commit_check"]
    assert reloc["state"] == "committed" and check["right"] is True, reloc
    assert check["position_error_m"] < RIGHT_POSITION and check["yaw_error_rad"] < RIGHT_YAW, check
    return metrics, reloc


def test_levelling_recovers_the_tilt_and_height_of_a_tilted_sensor():
    rng = np.random.default_rng(3)
    room = _room(rng)
    # a sensor 1.4 m above the floor at (4, 3), rolled 0.3 rad and pitched -0.15 rad (a handheld one's tilt)
    tilt = rotation_between(
        np.array([0.0, 0.0, 1.0]),
        np.array([np.sin(0.15), -np.sin(0.3), 1.0]) / np.linalg.norm([np.sin(0.15), -np.sin(0.3), 1.0]),
    )
    sensor = room - [4.0, 3.0, 1.4]
    sensor = sensor[np.linalg.norm(sensor, axis=1) < 12.0] @ tilt  # world -> sensor: R^T p
    lev = level_scan(sensor, np.random.default_rng(0))
    assert lev.height == pytest.approx(1.4, abs=0.01)
    expected_normal = tilt.T @ np.array([0.0, 0.0, 1.0])  # world up seen from the sensor
    assert np.degrees(np.arccos(lev.normal @ expected_normal)) < 0.2
    assert lev.tilt == pytest.approx(np.arccos(expected_normal[2]), abs=0.005)
    levelled = lev.level(sensor)
    assert np.median(levelled[levelled[:, 2] < -1.2, 2]) == pytest.approx(-1.4, abs=0.01)  # the floor, flat


def test_levelling_without_a_floor_takes_the_scan_as_level():
    walls_only = _room(np.random.default_rng(1))
    walls_only = walls_only[walls_only[:, 2] > 0.5] - [5.0, 4.0, 0.0]
    lev = level_scan(walls_only, np.random.default_rng(0), fallback_height=0.7)
    assert lev.inliers == 0 and lev.height == 0.7 and np.array_equal(lev.rotation, np.eye(3))


def test_projection_marks_the_band_occupied_and_the_ground_free():
    room = _room(np.random.default_rng(2))
    ground = GroundGrid.build(room, 0.5)
    grid = project_map(room, ground, 0.2, (0.5, 2.5))
    assert grid.resolution == 0.2 and np.allclose(grid.origin, [-2.2, -2.2, 0.0])  # MARGIN of 2 m, floored to cells
    at = grid.world_to_cell(np.array([[7.0, 2.15], [5.0, 0.02], [5.0, 4.0], [-1.0, 4.0]]))
    values = grid.data[at[:, 0], at[:, 1]]
    assert values.tolist() == [100, 100, 0, -1]  # the pillar, the south wall, the floor, outside the walls
    # The scan: only what lies in the band above its local floor (the lowest point of its 0.5 m cell), as x, y.
    # Cell x in [1, 1.5): floor 1.4 m below the sensor, a wall 0.9 and 2.6 m above it. Cell x in [5, 5.5): a yard
    # 1.2 m higher, its ground (in the band above the sensor's floor plane: the old cut projected it as a wall) and
    # a wall 0.7 m above it.
    scan = np.array(
        [[1.1, 0.0, -1.4], [1.2, 0.0, -0.5], [1.3, 0.0, 1.2], [5.1, 0.0, -0.2], [5.3, 0.0, -0.19], [5.2, 0.0, 0.5]]
    )
    assert project_scan(scan, (0.5, 2.5)).tolist() == [[1.2, 0.0], [5.2, 0.0]]


def _room_searched_once(points: int):
    """tests/room3d.py's room, a 3D global localizer on it, its state once started and before its first scan, and after one scan of
    `points` points taken with the sensor on the floor at (5, 4): (room, localizer, before, scan, after)."""
    from prism_loc.backend import EstimatorState
    from prism_loc.global3d.global_localizer import GlobalLocalizer3d

    room = _room(np.random.default_rng(3))
    localizer = GlobalLocalizer3d(
        Relocalization3dParams(), room, GroundGrid.build(room, 0.5), NdtVoxelMap.build(room, 1.0)
    )
    localizer.start(0.0)
    before = EstimatorState()
    localizer.fill_state(before)
    rng = np.random.default_rng(0)
    scan = room[rng.choice(len(room), points, replace=False)] - [5.0, 4.0, 0.0]
    localizer.add_scan(0.1, scan, np.zeros(3), np.eye(4), rng)
    after = EstimatorState()
    localizer.fill_state(after)
    return room, localizer, before, scan, after


def test_the_projection_is_handed_over_once_built_as_a_copy_of_the_searched_grid():
    """The studio draws the grid the search runs on (drawables["projection"]): absent before a search builds it,
    then exactly project_map's cells, origin and resolution, and a copy (drawing cannot touch the search)."""
    room, localizer, before, _, state = _room_searched_once(4000)
    assert "projection" not in before.drawables and before.relocalization == "searching"
    params, ground = localizer.params, localizer.ground
    drawn = state.drawables["projection"]
    band = (params.reloc3d_band_low, params.reloc3d_band_high)
    expected = project_map(room, ground, params.reloc3d_grid_resolution, band)
    assert np.array_equal(drawn["occupancy"], expected.data) and drawn["occupancy"].dtype == np.int8
    assert drawn["origin"].tolist() == expected.origin[:2].tolist() and drawn["resolution"] == 0.2
    assert drawn["band"].tolist() == [0.5, 2.5]
    drawn["occupancy"][:] = -1
    assert np.array_equal(localizer.searcher.grid.data, expected.data)
    # the search ran on that grid: a scan's worth of candidates, and the status past "searching"
    assert state.relocalization == "pending: waiting for motion" and len(state.candidates) >= 1


def test_the_scan_searched_with_is_handed_over_once_and_lies_on_the_map_at_the_best_candidate():
    """drawables["candidates3d"]["scan"]: the last scan in the base frame, every n-th point up to DRAWN_SCAN_POINTS,
    a copy; put at the best candidate's transform (as the studio puts it) it lies on the room's surfaces."""
    from scipy.spatial import cKDTree

    from prism_loc.backend import EstimatorState
    from prism_loc.global3d.global_localizer import DRAWN_SCAN_POINTS

    room, localizer, idle, scan, state = _room_searched_once(4500)
    assert "scan" not in idle.drawables["candidates3d"]  # no scan yet, no hypotheses: nothing to draw at them
    drawn = state.drawables["candidates3d"]
    assert drawn["scan"].dtype == np.float32 and drawn["scan"].shape == (1500, 3) <= (DRAWN_SCAN_POINTS, 3)
    np.testing.assert_array_equal(drawn["scan"], scan[::3].astype(np.float32))
    transforms, posteriors = drawn["transforms"], drawn["posteriors"]
    best = int(np.argmax(posteriors))
    on_map = cKDTree(room).query(drawn["scan"] @ transforms[best, :3, :3].T + transforms[best, :3, 3])[0]
    assert np.median(on_map) < 0.03 and np.allclose(transforms[best, :2, 3], [5.0, 4.0], atol=0.3)
    drawn["scan"][:] = 0.0
    again = EstimatorState()
    localizer.fill_state(again)
    np.testing.assert_array_equal(again.drawables["candidates3d"]["scan"], scan[::3].astype(np.float32))


# --- the matrix world ---------------------------------------------------------------------------------------------

pytest.importorskip("open3d")
pytest.importorskip("trimesh")

from matrix3d_worlds import WORLDS  # noqa: E402

from prism_loc.io.log_reader import open_log  # noqa: E402
from prism_loc.maps.pcd import read_pcd  # noqa: E402
from prism_loc.sim3d.simulate import simulate3d  # noqa: E402


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    kwargs = dict(WORLDS["at_rest"].kwargs(), duration=7.0, gnss_outage=None, gnss_jump=None)
    return simulate3d(tmp_path_factory.mktemp("global3d_at_rest"), **kwargs)


def _truth_planar(world, stamp: float) -> np.ndarray:
    position, rotation = world.pose_at(np.array([stamp]))
    return np.array([position[0, 0], position[0, 1], np.arctan2(rotation[0, 1, 0], rotation[0, 0, 0])])


def test_one_scan_finds_the_right_pose_first_on_flat_ground_and_on_the_ramp(world):
    from prism_loc.global3d.search import GlobalSearch3d

    points = read_pcd(world.map_path).xyz.astype(float)
    search = GlobalSearch3d(
        Relocalization3dParams(), points, GroundGrid.build(points, 0.5), NdtVoxelMap.build(points, 1.0)
    )
    clouds = [m.msg for m in open_log(world.log_path).messages(["/points"])]
    rng = np.random.default_rng(0)
    for index in (0, 60):  # standing at the start; on the ramp, pitched 0.13 rad
        cloud = clouds[index]
        base_p, base_r = world.pose_at(np.array([cloud.stamp]))
        lidar_p, lidar_r = world.frame_pose_at("lidar", np.array([cloud.stamp]))
        mount_r = base_r[0].T @ lidar_r[0]
        mount_t = base_r[0].T @ (lidar_p[0] - base_p[0])
        found = search.search(cloud.xyz.astype(float) @ mount_r.T + mount_t, mount_t, rng)
        truth = _truth_planar(world, cloud.stamp)
        best = found.planar[0]
        assert np.hypot(*(best[:2] - truth[:2])) < RIGHT_POSITION
        assert abs((best[2] - truth[2] + np.pi) % (2 * np.pi) - np.pi) < RIGHT_YAW
        # the refined z is the truth's (the ground plus the base's 0 m): roll and pitch came from the levelling
        assert found.transforms[0, 2, 3] == pytest.approx(base_p[0, 2], abs=0.1)
        assert found.fits[0] > 0.8 and (len(found.fits) == 1 or found.fits[0] > found.fits[1] + 0.2)
        # the floor's tilt is the base's (the lidar's mount is levelled with it): 0 at the start, 0.13 rad on the ramp
        assert found.levelling.tilt == pytest.approx(np.arccos(base_r[0, 2, 2]), abs=0.03)


def test_ndt3d_starts_without_a_pose_and_commits_the_right_one(world):
    from prism_loc.replay.open_session import open_session

    session = open_session(world.log_path, map_path=world.map_path, backend="ndt3d", seed=0, global_localization=True)
    session.run_to_end()
    metrics, reloc = _committed(session)
    # The drive stands 1 s, then starts: 4 counted scans 0.5 m apart after the search scan, within 10 s of motion.
    assert 1.0 < reloc["commit_time_s"] < 6.0
    assert reloc["scans_used"] == 5  # the search scan and bbs_verify_scans counted ones
    assert set(reloc["skipped_reasons"]) == {"waiting for motion"}
    assert max(c["posterior"] for c in reloc["candidates"]) >= 0.95
    # After the commit the filter tracks: from 0.5 s after it, within the matrix's ndt3d bound (0.25 m max).
    assert metrics["translation_error_m"]["after_settle"]["max"] < 0.25
    values = session.diagnostics().values  # the seed's relocalization values, as laser2d reports them
    assert (values["relocalization"], values["relocalization_scans_used"]) == ("committed", "5")
    assert int(values["relocalization_scans_skipped"]) == sum(reloc["skipped_reasons"].values())


def test_lidar3d_starts_without_a_pose_its_hypotheses_at_constant_velocity(world):
    """LiDAR alone: no odometry carries the hypotheses, each is predicted at its own constant velocity and
    registered on every cloud; the best one's motion opens the motion gate."""
    from prism_loc.replay.open_session import open_session

    session = open_session(world.log_path, map_path=world.map_path, backend="lidar3d", seed=0, global_localization=True)
    session.run_to_end()
    metrics, reloc = _committed(session)
    # standing still for 1 s opens no gate: the same 4 counted scans 0.5 m apart as with ndt3d's odometry
    assert 1.0 < reloc["commit_time_s"] < 6.0
    assert reloc["scans_used"] == 5 and set(reloc["skipped_reasons"]) == {"waiting for motion"}
    assert max(c["posterior"] for c in reloc["candidates"]) >= 0.95
    # then lidar3d tracks from the committed pose (lidar3d's 15 mm on its own drive)
    assert metrics["translation_error_m"]["after_settle"]["max"] < 0.02
    values = session.diagnostics().values
    assert (values["relocalization"], values["relocalization_scans_used"]) == ("committed", "5")


def test_lidar3d_lost_after_a_wrong_seed_searches_again_and_recovers(world):
    """A seed 5 m and 1.5 rad off: max_refused_scans (3) refused clouds say lost, and with
    global_localization_at_start the whole map is searched again from that cloud on."""
    from prism_loc.replay.open_session import open_session

    session = open_session(world.log_path, map_path=world.map_path, backend="lidar3d", seed=0, global_localization=True)
    session.post_initial_pose(np.array([5.0, -2.0, 1.5]), np.diag([0.1, 0.1, 0.05]), stamp=session.start + 0.5)
    session.run_to_end()
    metrics, reloc = _committed(session)
    assert reloc["started_stamp"] - session.start == pytest.approx(0.8, abs=0.01)  # clouds at 0.6, 0.7, 0.8 s refused
    assert metrics["translation_error_m"]["after_settle"]["max"] < 0.02


# --- fusion3d: no GNSS (an outage over the whole drive), and with RTK ------------------------------------------------

from matrix3d_worlds import DATUM  # noqa: E402


@pytest.fixture(scope="module")
def world_without_gnss(tmp_path_factory):
    kwargs = dict(WORLDS["at_rest"].kwargs(), duration=9.0, gnss_outage=(0.0, 9.0), gnss_jump=None)
    return simulate3d(tmp_path_factory.mktemp("global3d_no_gnss"), **kwargs)


def _fusion3d(world, *overrides: str):
    from prism_loc.replay.open_session import open_session

    return open_session(world.log_path, map_path=world.map_path, backend="fusion3d", seed=0,
                        global_localization=True, overrides=(*DATUM, *overrides))  # fmt: skip


def test_fusion3d_without_gnss_starts_from_the_search(world_without_gnss):

    session = _fusion3d(world_without_gnss)
    session.run_to_end()
    metrics, reloc = _committed(session)
    assert 1.0 < reloc["commit_time_s"] < 6.0
    values = session.diagnostics().values
    assert values["yaw_source"] == "initial_pose"  # the commit is the initializer's pose; roll, pitch from gravity
    assert metrics["translation_error_m"]["after_settle"]["max"] < 0.02


def test_fusion3d_lost_without_gnss_searches_again(world_without_gnss):
    """A seed 5 m / 1.5 rad off at 4 s: every registration refused, no fix, for global_localization_lost_time
    (1 s here): the map is searched again and the commit re-seeds the running filter."""

    session = _fusion3d(world_without_gnss, "global_localization_lost_time=1.0")
    session.post_initial_pose(np.array([5.0, -2.0, 1.5]), np.diag([0.1, 0.1, 0.05]), stamp=session.start + 4.0)
    session.run_to_end()
    metrics, reloc = _committed(session)
    assert 5.0 <= reloc["started_stamp"] - session.start <= 5.3  # 1 s after the wrong seed's last correction
    assert session.diagnostics().values["yaw_source"] == "global localization"
    assert metrics["translation_error_m"]["after_settle"]["max"] < 0.02


def test_fusion3d_with_rtk_takes_the_fix_and_cancels_the_search(world):
    """With fixes the filter starts from the first fix and the NDT yaw sweep there: the search is cancelled and
    not reported, and the fixes keep the lost clock from running."""
    session = _fusion3d(world)
    session.run_to_end()
    values = session.diagnostics().values
    assert values["yaw_source"] == "caller: ndt_yaw_sweep" and "relocalization" not in values

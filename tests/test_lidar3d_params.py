"""lidar3d's parameter spec (the cross-field checks; tests/test_params.py rejects every out-of-range value of every
backend), its registry entry, and the 6-DoF form of `--initial-pose`."""

from __future__ import annotations

import pytest

from app.arg_types import initial_pose_values
from prism_loc import params as P
from prism_loc.backends import backend_spec
from prism_loc.errors import UserError
from prism_loc.lidar3d import Lidar3dParams
from prism_loc.replay.params_files import load_params_file


def test_the_registry_entry_says_pointcloud2_alone_against_a_pcd():
    spec = backend_spec("lidar3d")
    assert (spec.map_kind, spec.inputs, spec.needs_odometry, spec.map_required) == (
        "point_cloud",
        ("points",),
        False,
        True,
    )
    assert spec.Params is Lidar3dParams


def test_a_coarse_stage_not_coarser_than_the_fine_one_is_refused_by_name():
    with pytest.raises(UserError, match=r"ndt_coarse_resolution \(1.0\) must exceed ndt_resolution \(1.0\), or be 0"):
        Lidar3dParams(ndt_coarse_resolution=1.0)
    assert Lidar3dParams(ndt_coarse_resolution=0.0).ndt_coarse_resolution == 0.0  # no coarse stage


def test_neighbourhoods_other_than_1_7_27_and_crossed_ranges_are_refused():
    with pytest.raises(UserError, match=r"ndt_neighbours 5: expected 1, 7 or 27"):
        Lidar3dParams(ndt_neighbours=5)
    with pytest.raises(UserError, match=r"scan_max_range \(1.0\) must exceed scan_min_range \(2.0\)"):
        Lidar3dParams(scan_min_range=2.0, scan_max_range=1.0)


def test_a_parameter_file_round_trips(tmp_path):
    params = P.replace(Lidar3dParams(), set_initial_pose=True, initial_pose_roll=-0.24, ndt_coarse_resolution=3.0)
    path = tmp_path / "lidar3d.yaml"
    P.dump_yaml(params, path, backend="lidar3d")
    assert load_params_file("lidar3d", path) == params


def test_initial_pose_takes_six_numbers_only_for_a_six_dof_backend():
    assert initial_pose_values([1, 2, 3, 0.1, -0.2, 1.5], has_z=True, full=True) == [1, 2, 3, 0.1, -0.2, 1.5]
    assert initial_pose_values([1, 2, 1.5], has_z=True, full=True) == [1, 2, 1.5]
    with pytest.raises(UserError, match=r"^--initial-pose: expected X Y YAW or X Y Z YAW, got 6 numbers$"):
        initial_pose_values([1, 2, 3, 0.1, -0.2, 1.5], has_z=True)
    with pytest.raises(UserError, match=r"^--initial-pose: expected X Y YAW or X Y Z YAW or X Y Z ROLL PITCH YAW, "):
        initial_pose_values([1, 2, 3, 4, 5], has_z=True, full=True)

"""Laser2dParams: nav2 parameter files load, every declared range is enforced, cross-field rules name the fields."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import pytest

from prism_loc import params as P
from prism_loc.backends import BACKENDS, get_backend
from prism_loc.errors import UserError
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams, load_laser2d_params
from prism_loc.laser2d.params import NAV2_IGNORED_KEYS

# The amcl section of nav2_bringup's nav2_params.yaml (Humble / Jazzy), plus the plumbing keys a real file carries.
NAV2_FILE = textwrap.dedent(
    """
    amcl:
      ros__parameters:
        use_sim_time: True
        alpha1: 0.3
        alpha2: 0.25
        alpha3: 0.2
        alpha4: 0.15
        alpha5: 0.1
        base_frame_id: "base_link"
        beam_skip_distance: 0.5
        beam_skip_error_threshold: 0.9
        beam_skip_threshold: 0.3
        do_beamskip: false
        global_frame_id: "map"
        lambda_short: 0.1
        laser_likelihood_max_dist: 2.0
        laser_max_range: 100.0
        laser_min_range: -1.0
        laser_model_type: "likelihood_field"
        max_beams: 60
        max_particles: 2000
        min_particles: 500
        odom_frame_id: "odom"
        pf_err: 0.05
        pf_z: 0.99
        recovery_alpha_fast: 0.1
        recovery_alpha_slow: 0.001
        resample_interval: 1
        robot_model_type: "nav2_amcl::OmniMotionModel"
        save_pose_rate: 0.5
        sigma_hit: 0.2
        tf_broadcast: true
        transform_tolerance: 1.0
        update_min_a: 0.2
        update_min_d: 0.25
        z_hit: 0.5
        z_max: 0.05
        z_rand: 0.5
        z_short: 0.05
        scan_topic: scan
        set_initial_pose: true
        initial_pose:
          x: 1.5
          y: -2.0
          z: 0.0
          yaw: 0.7
        bond_heartbeat_period: 0.1
        introspection_mode: "disabled"
        first_map_only: false
        freespace_downsampling: true
    amcl_map_client:
      ros__parameters:
        use_sim_time: True
    """
)


def test_nav2_params_file_loads_with_nav2_names_and_plugin_names(tmp_path):
    path = tmp_path / "nav2_params.yaml"
    path.write_text(NAV2_FILE)
    params = load_laser2d_params(path)
    assert (params.rot_noise_from_rot, params.rot_noise_from_trans) == (0.3, 0.25)
    assert (params.trans_noise_from_trans, params.trans_noise_from_rot, params.strafe_noise_from_trans) == (
        0.2,
        0.15,
        0.1,
    )
    assert params.robot_model_type == "omnidirectional"
    assert params.base_frame_id == "base_link"
    assert (params.recovery_alpha_slow, params.recovery_alpha_fast) == (0.001, 0.1)
    assert (params.initial_pose_x, params.initial_pose_y, params.initial_pose_yaw) == (1.5, -2.0, 0.7)
    assert params.set_initial_pose is True and params.freespace_downsampling is True
    assert {"use_sim_time", "bond_heartbeat_period", "introspection_mode"} <= NAV2_IGNORED_KEYS


def test_nav2_file_with_an_unknown_key_names_it(tmp_path):
    path = tmp_path / "nav2_params.yaml"
    path.write_text(NAV2_FILE.replace("alpha5: 0.1", "alpha6: 0.1"))
    with pytest.raises(UserError, match=r"nav2_params.yaml.*alpha6"):
        load_laser2d_params(path)


def test_defaults_are_nav2_defaults():
    # Values of nav2_amcl/src/amcl_node.cpp add_parameter(...), spot-checked across the groups; where ours depart
    # (chosen on tests/test_laser2d_matrix.py and tests/test_laser2d_real_logs.py), nav2_defaults() gives nav2's.
    p = Laser2dParams()
    nav2 = P.nav2_defaults(Laser2dParams)
    assert (p.max_particles, p.min_particles) == (2000, 500)
    assert (nav2.rot_noise_from_trans, nav2.max_beams, nav2.sigma_hit) == (0.2, 60, 0.2)
    assert (p.rot_noise_from_rot, p.rot_noise_from_trans, p.max_beams, p.sigma_hit) == (0.2, 0.2, 240, 0.1)
    assert (p.trans_noise_from_trans, p.trans_noise_from_rot) == (0.2, 0.2)  # nav2's again (issue 11 had 0.05)
    assert (nav2.update_min_d, nav2.update_min_a) == (0.25, 0.2)  # an update at every scan that moved: ours 0, 0
    assert (p.pf_err, p.pf_z, p.update_min_d, p.update_min_a) == (0.05, 0.99, 0.0, 0.0)
    assert (p.z_hit, p.z_rand, p.laser_likelihood_max_dist) == (0.5, 0.5, 2.0)
    assert (p.base_frame_id, p.odom_frame_id, p.global_frame_id) == ("base_footprint", "odom", "map")
    assert p.initial_std_yaw == pytest.approx(math.pi / 12)


def test_every_nav2_alias_is_accepted_by_replace():
    defaults = Laser2dParams()
    for info in P.spec(Laser2dParams):
        if info.nav2 is not None:
            assert getattr(P.replace(defaults, **{info.nav2: info.default}), info.name) == info.default


def test_cross_field_rules_name_the_fields(tmp_path):
    with pytest.raises(UserError, match=r"min_particles \(3000\).*max_particles \(2000\)"):
        Laser2dParams(min_particles=3000)
    with pytest.raises(UserError, match=r"z_hit \+ z_rand"):
        Laser2dParams(z_hit=0.0, z_rand=0.0)
    path = tmp_path / "bad.yaml"
    path.write_text("backend: laser2d\nparams:\n  min_particles: 10\n  max_particles: 5\n")
    with pytest.raises(UserError, match=r"bad.yaml: min_particles"):
        load_laser2d_params(path)


def test_our_file_round_trips_and_nav2_dump_reloads(tmp_path):
    params = Laser2dParams(rot_noise_from_rot=0.05, laser_model_type="likelihood_field_prob", max_particles=900)
    P.dump_yaml(params, tmp_path / "ours.yaml", backend="laser2d")
    assert load_laser2d_params(tmp_path / "ours.yaml") == params
    P.dump_nav2_yaml(params, tmp_path / "nav2.yaml", nav2_node="amcl")
    reloaded = load_laser2d_params(tmp_path / "nav2.yaml")
    # Only our additions (initial std, bbs_*) are not in the nav2 file: they come back as defaults.
    nav2_fields = {i.name for i in P.spec(Laser2dParams) if i.nav2 is not None}
    assert {n: getattr(reloaded, n) for n in nav2_fields} == {n: getattr(params, n) for n in nav2_fields}


def test_params_subclass_carries_the_relocalization_fields():
    names = {f.name for f in dataclasses.fields(Laser2dParams)}
    assert "bbs_top_k" in names and "max_particles" in names


def test_backend_registry():
    assert get_backend("laser2d") is Laser2dLocalizer
    assert BACKENDS["laser2d"].Params is Laser2dParams
    with pytest.raises(
        UserError, match=r"backend 'nosuch' is unknown; known backends: fusion3d, laser2d, lidar3d, ndt3d"
    ):
        get_backend("nosuch")

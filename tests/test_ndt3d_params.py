"""Ndt3dParams: defaults valid, every out-of-range value refused naming the field, laser2d's names where shared."""

from __future__ import annotations

import pytest

from prism_loc import params as P
from prism_loc.backends import BACKENDS, get_backend
from prism_loc.errors import UserError
from prism_loc.laser2d import Laser2dLocalizer, Laser2dParams
from prism_loc.ndt3d import Ndt3dLocalizer, Ndt3dParams, load_ndt3d_params

NDT_ONLY = {
    "ndt_resolution", "ndt_min_points_per_voxel", "ndt_eigen_ratio", "ndt_outlier_ratio", "likelihood_temperature",
    "scan_points", "scan_leaf_size", "scan_min_range", "scan_max_range", "scan_min_height", "scan_max_height",
    "score_ground_clearance", "deskew_cloud", "ground_cell_size", "base_height",
}  # fmt: skip
# 3D global localization's own (the projection and the NDT refinement); its bbs_* fields are laser2d's
NDT_ONLY |= {info.name for info in P.spec(Ndt3dParams) if info.name.startswith("reloc3d_")}


def test_defaults_are_valid_and_documented():
    p = Ndt3dParams()
    P.validate(p)
    assert (p.ndt_resolution, p.ndt_min_points_per_voxel, p.ndt_eigen_ratio, p.ndt_outlier_ratio) == (
        1.0,
        6,
        0.01,
        0.55,
    )
    assert 500 <= p.scan_points <= 1000
    for info in P.spec(Ndt3dParams):
        assert info.doc and info.group, info.name
        if info.kind in ("int", "float"):
            assert info.low <= info.default <= info.high and info.step > 0, info.name


def test_direct_construction_is_checked_too():
    with pytest.raises(UserError, match=r"ndt_resolution"):
        Ndt3dParams(ndt_resolution=0.0)
    with pytest.raises(UserError, match=r"min_particles \(3000\).*max_particles \(1000\)"):
        Ndt3dParams(min_particles=3000)
    with pytest.raises(UserError, match=r"scan_max_range \(1.0\) must exceed scan_min_range \(2.0\)"):
        Ndt3dParams(scan_min_range=2.0, scan_max_range=1.0)
    with pytest.raises(UserError, match=r"scan_max_height"):
        Ndt3dParams(scan_min_height=1.0, scan_max_height=0.5)
    with pytest.raises(UserError, match=r"reloc3d_band_high \(0.4\) must exceed reloc3d_band_low \(0.5\)"):
        Ndt3dParams(reloc3d_band_high=0.4)


def test_the_mcl_parameters_carry_laser2d_names_units_and_aliases():
    laser = {info.name: info for info in P.spec(Laser2dParams)}
    shared = [info for info in P.spec(Ndt3dParams) if info.name not in NDT_ONLY]
    assert len(shared) >= 25
    for info in shared:
        assert info.name in laser, f"{info.name} is not a laser2d parameter"
        other = laser[info.name]
        assert (info.kind, info.unit, info.nav2, info.group) == (other.kind, other.unit, other.nav2, other.group)


def test_yaml_round_trip(tmp_path):
    params = P.replace(
        Ndt3dParams(), scan_points=800, likelihood_temperature=0.03, score_ground_clearance=0.5, alpha1=0.1
    )
    P.dump_yaml(params, tmp_path / "ndt3d.yaml", backend="ndt3d")
    assert load_ndt3d_params(tmp_path / "ndt3d.yaml") == params


def test_registry_and_map_kinds():
    assert get_backend("ndt3d") is Ndt3dLocalizer and BACKENDS["ndt3d"].Params is Ndt3dParams
    assert Ndt3dLocalizer.map_kind == "point_cloud" and Laser2dLocalizer.map_kind == "occupancy_grid"
    assert Ndt3dLocalizer.name == "ndt3d"


def test_ndt3d_imports_nothing_from_laser2d():
    import subprocess
    import sys

    code = "import sys, prism_loc.ndt3d; print(sorted(m for m in sys.modules if m.startswith('prism_loc.laser2d')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"

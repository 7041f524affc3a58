"""RelocalizationParams: every field declared once, ranges enforced with the field's name, YAML round trip."""

from __future__ import annotations

import dataclasses

import pytest

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.relocalization.params import RelocalizationParams


def test_every_field_is_a_bbs_parameter_of_the_relocalization_group_with_a_valid_default():
    infos = P.spec(RelocalizationParams)
    assert len(infos) == len(dataclasses.fields(RelocalizationParams)) == 23
    assert all(i.group == "relocalization" and i.doc for i in infos)
    # The search's fields are prefixed; the one trigger is named for what it does.
    assert [i.name for i in infos if not i.name.startswith("bbs_")] == ["global_localization_at_start"]
    assert RelocalizationParams().global_localization_at_start is False
    P.validate(RelocalizationParams())
    assert RelocalizationParams().bbs_verify_min_translation == 0.3  # the brief's motion gate
    assert RelocalizationParams().bbs_verify_min_rotation == 0.3


@pytest.mark.parametrize("info", [i for i in P.spec(RelocalizationParams) if i.kind in ("int", "float")], ids=str)
def test_out_of_range_values_are_rejected_naming_the_field(info):
    for bad in (info.low - 1, info.high + 1):
        with pytest.raises(UserError, match=rf"reloc\.yaml: {info.name}: .* is outside"):
            P.from_mapping(RelocalizationParams, {info.name: bad}, source="reloc.yaml")


def test_yaml_round_trip_and_cli_override(tmp_path):
    params = P.with_overrides(RelocalizationParams(), ["bbs_top_k=7", "bbs_verify_temperature=5.5"])
    assert (params.bbs_top_k, params.bbs_verify_temperature) == (7, 5.5)
    P.dump_yaml(params, tmp_path / "reloc.yaml", backend="relocalization")
    assert P.load_yaml(RelocalizationParams, tmp_path / "reloc.yaml", backend="relocalization") == params
    with pytest.raises(UserError, match="unknown parameter bbs_top_kk"):
        P.with_overrides(params, ["bbs_top_kk=3"])

"""Tuning labels wrap between words, never inside an identifier; the exact name leads the hint."""

from __future__ import annotations

from app.studio.tuning_panel import control_label, hint_for
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.ndt3d.params import Ndt3dParams
from prism_loc.params import spec


def test_every_label_is_words_and_every_hint_starts_with_the_identifier():
    for params_type in (Laser2dParams, Ndt3dParams):
        for info in spec(params_type):
            label = control_label(info)
            assert "_" not in label and "." not in label.split(" [")[0], label
            assert hint_for(info).startswith(f"{info.name}: "), info.name
    by_name = {info.name: info for info in spec(Laser2dParams)}
    assert control_label(by_name["laser_likelihood_max_dist"]) == "laser likelihood max dist [m]"

"""laser2d's parameters pick its motion and sensor models (the models themselves are tested on their own)."""

from __future__ import annotations

import numpy as np

from prism_loc.laser2d.beam_model import BeamModel
from prism_loc.laser2d.likelihood_field import LikelihoodFieldModel, LikelihoodFieldProbModel
from prism_loc.laser2d.models import make_sensor_model
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.maps.occupancy import OccupancyGrid
from prism_loc.mcl.motion import DifferentialMotionModel, OmniMotionModel, make_motion_model


def test_robot_model_type_picks_the_motion_model_with_nav2_s_alphas():
    p = Laser2dParams(
        rot_noise_from_rot=0.1,
        rot_noise_from_trans=0.2,
        trans_noise_from_trans=0.3,
        trans_noise_from_rot=0.4,
        strafe_noise_from_trans=0.5,
    )
    diff = make_motion_model(p)
    assert isinstance(diff, DifferentialMotionModel)
    assert (diff.alpha1, diff.alpha2, diff.alpha3, diff.alpha4) == (0.1, 0.2, 0.3, 0.4)
    omni = make_motion_model(Laser2dParams(robot_model_type="omnidirectional", strafe_noise_from_trans=0.5))
    assert isinstance(omni, OmniMotionModel) and omni.alpha5 == 0.5


def test_laser_model_type_picks_the_sensor_model():
    grid = OccupancyGrid(np.zeros((10, 10), dtype=np.int8), 0.1, np.zeros(3))
    expected = {"beam": BeamModel, "likelihood_field": LikelihoodFieldModel}
    expected["likelihood_field_prob"] = LikelihoodFieldProbModel
    for name, cls in expected.items():
        assert type(make_sensor_model(Laser2dParams(laser_model_type=name), grid)) is cls

"""The sensor model a parameter set names (the motion model it names: `prism_loc.mcl.motion.make_motion_model`)."""

from __future__ import annotations

from prism_loc.laser2d.beam_model import BeamModel
from prism_loc.laser2d.likelihood_field import LikelihoodFieldModel, LikelihoodFieldProbModel, SensorModel
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.maps.occupancy import OccupancyGrid


def make_sensor_model(params: Laser2dParams, grid: OccupancyGrid) -> SensorModel:
    """The model named by `params.laser_model_type`."""
    if params.laser_model_type == "beam":
        return BeamModel(
            grid, params.z_hit, params.z_short, params.z_max, params.z_rand, params.sigma_hit, params.lambda_short
        )
    if params.laser_model_type == "likelihood_field_prob":
        return LikelihoodFieldProbModel(
            grid,
            params.z_hit,
            params.z_rand,
            params.sigma_hit,
            params.laser_likelihood_max_dist,
            params.do_beamskip,
            params.beam_skip_distance,
            params.beam_skip_threshold,
            params.beam_skip_error_threshold,
            params.importance_factor,
            params.field_from_surfaces,
        )
    return LikelihoodFieldModel(
        grid,
        params.z_hit,
        params.z_rand,
        params.sigma_hit,
        params.laser_likelihood_max_dist,
        params.field_from_surfaces,
    )

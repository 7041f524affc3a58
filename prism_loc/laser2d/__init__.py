"""Likelihood-field KLD-MCL with nav2_amcl parity: `Laser2dParams`, `Laser2dLocalizer(params, grid, seed)`."""

from prism_loc.laser2d.localizer import Laser2dLocalizer
from prism_loc.laser2d.params import Laser2dParams, load_laser2d_params

__all__ = ["Laser2dLocalizer", "Laser2dParams", "load_laser2d_params"]

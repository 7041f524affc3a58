"""Likelihood-field KLD-MCL with nav2_amcl parity: `Laser2dParams`, `Laser2dLocalizer(params, grid, seed)`.

Modules, one stage each (beluga's layout): params (the tuning surface), scan (beam selection, endpoint indexing),
deskew, likelihood_field and beam_model (sensor models), models (the sensor model a parameter set names),
map_checks, relocalize (laser2d's side of global relocalization), filter_state (what a snapshot copies, the
counters), scan_input (a scan into the beams an update weighs, the status after it, the raw scan before a pose),
update (propagate, reweight, recovery), localizer (the filter's flow). The
sensor-independent stages (motion models, update / resample policies, recovery, KLD resampling, clustering,
seeding, the filter state and its steps, odometry TF) and the declarations of the shared MCL parameters are
`prism_loc.mcl`'s, shared with the other MCL backends.

Where we differ from nav2_amcl, on purpose (each is explained where it is coded):
- max_beams are taken from the valid returns (nav2 steps over all of them, then skips the invalid ones);
- resampling is low-variance + a random shuffle + the KLD prefix (nav2 draws multinomially one by one);
- KLD yaw bins wrap around +-pi, and a cluster's circular variance uses its normalised weights;
- scans are deskewed with the odometry velocity (`deskew_scan`; off gives nav2's behaviour);
- the default laser model is likelihood_field_prob with importance_factor 0.05 (nav2: likelihood_field, and 1);
- weights are normalised in the log domain, so 720 beams of likelihood_field_prob do not underflow;
- the reported covariance is the heaviest cluster's (nav2 publishes the whole set's with that cluster's mean);
- random particles are uniform within free cells (nav2 uses the cell centres).
"""

from prism_loc.laser2d.localizer import Laser2dLocalizer
from prism_loc.laser2d.params import Laser2dParams, load_laser2d_params

__all__ = ["Laser2dLocalizer", "Laser2dParams", "load_laser2d_params"]

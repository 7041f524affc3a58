"""ndt3d: NDT-MCL (Saarinen et al. IROS 2013) over a .pcd map; planar particles standing on the map's ground.

Modules, one idea each: params (the tuning surface, laser2d's MCL names plus the NDT and cloud ones), ground (the
ground grid: z, roll, pitch under a particle; random poses on it), scan (a cloud into the base frame, cropped,
downsampled, drawn, deskewed), sensor (the NDT score of the scan at each particle), filter_state (what a snapshot
copies, the counters), update (one measurement update over the shared MCL stages), estimate (full pose, 6 x 6
covariance, the scored cloud), state_view (the EstimatorState, drawables and UpdateResult), localizer (the filter's
flow, a `prism_loc.backend.Estimator`). The particle-filter stages
and the MCL parameter declarations come from `prism_loc.mcl`, the NDT map and score from `prism_loc.ndt`; nothing
here imports laser2d.
"""

from prism_loc.ndt3d.ground import GroundGrid, GroundSampler
from prism_loc.ndt3d.localizer import Ndt3dLocalizer
from prism_loc.ndt3d.params import Ndt3dParams, load_ndt3d_params

__all__ = ["GroundGrid", "GroundSampler", "Ndt3dLocalizer", "Ndt3dParams", "load_ndt3d_params"]

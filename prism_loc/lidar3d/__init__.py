"""lidar3d: LiDAR-only 6-DoF tracking against a .pcd map (PointCloud2 alone: no IMU, GNSS or odometry).

Modules, one idea each: params (the tuning surface), motion (the constant-velocity prediction on SE(3)), matching
(coarse-to-fine NDT registration, judged, its covariance), seed (a planar or 6-DoF seed as a 6-DoF pose, planar
ones on the map's ground), localizer (the tracking loop, a `prism_loc.backend.Estimator`). The NDT map and
registration come from `prism_loc.ndt`, the cloud preparation and the ground grid from ndt3d's modules.
"""

from prism_loc.lidar3d.localizer import Lidar3dLocalizer
from prism_loc.lidar3d.params import Lidar3dParams, load_lidar3d_params

__all__ = ["Lidar3dLocalizer", "Lidar3dParams", "load_lidar3d_params"]

"""The NDT map and score shared by the 3D backends (ndt3d: NDT-MCL, Saarinen et al. IROS 2013; fusion3d: NDT
registration by Newton's method, Magnusson 2009).

Modules, one idea each: voxel_map (the voxel grid of normal distributions and its 1- / 7-voxel lookups),
voxel_hash (O(1) key lookups for the batched score), dense_index (its kernel's dense grid of voxel numbers), euler
(pose angles and their derivatives), score (the score of one pose with gradient and Hessian, Magnusson 2009 eqs.
6.9-6.13), batch_score (the score of many poses).
"""

from prism_loc.ndt.batch_score import planar_poses, score_planar, score_poses
from prism_loc.ndt.euler import pose_matrix, pose_vector
from prism_loc.ndt.score import NdtScore, gauss_constants, score, score_derivatives
from prism_loc.ndt.voxel_map import NdtVoxelMap

__all__ = [
    "NdtScore",
    "NdtVoxelMap",
    "gauss_constants",
    "planar_poses",
    "pose_matrix",
    "pose_vector",
    "score",
    "score_derivatives",
    "score_planar",
    "score_poses",
]

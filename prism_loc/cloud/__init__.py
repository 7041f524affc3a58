"""3D point clouds as plain arrays: deskewing over the sweep and preprocessing before registration (numpy only).

Clouds are (M, 3) float32 in the sensor frame with per-point times (M,) float64 s relative to the stamp,
as `prism_loc.io.pointcloud2` decodes them.
"""

from prism_loc.cloud.deskew import ConstantTwist, PoseInterpolator, PoseTrack, deskew, se3_exp
from prism_loc.cloud.preprocess import height_mask, preprocess, random_subsample, range_mask, voxel_downsample

__all__ = [
    "ConstantTwist",
    "PoseInterpolator",
    "PoseTrack",
    "deskew",
    "height_mask",
    "preprocess",
    "random_subsample",
    "range_mask",
    "se3_exp",
    "voxel_downsample",
]

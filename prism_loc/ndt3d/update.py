"""One NDT-MCL measurement update over the filter state, from the shared stages of `prism_loc.mcl` as laser2d
composes its own: propagate (odometry motion model) -> reweight (NDT score with z, roll, pitch from the ground grid;
sensor.py) -> recovery averages -> resample every resample_interval updates (KLD, random poses on the ground). And
the height above the ground of a cloud's points at the pose odometry predicts, for the cloud's ground crop."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from prism_loc.geometry import compose
from prism_loc.mcl.filter import resample
from prism_loc.mcl.motion import MotionModel
from prism_loc.mcl.resample import effective_sample_size
from prism_loc.ndt import pose_matrix
from prism_loc.ndt3d.filter_state import Ndt3dFilter
from prism_loc.ndt3d.ground import GroundGrid, GroundSampler
from prism_loc.ndt3d.params import Ndt3dParams
from prism_loc.ndt3d.sensor import NdtSensorModel


def measurement_update(
    f: Ndt3dFilter,
    p: Ndt3dParams,
    sensor: NdtSensorModel,
    motion: MotionModel,
    sampler: GroundSampler,
    points: np.ndarray,
    odom_pose: np.ndarray,
    first: bool,
    rng: np.random.Generator,
) -> tuple[float, np.ndarray | None, np.ndarray]:
    """The particles moved (not on the first update after a seed), reweighted by `points` (M, 3) in the base frame
    and resampled when due (random poses from `sampler`). Returns the effective sample size
    before resampling, the resampling's KLD bins (None when it did not resample) and the particles' (N, 3) z,
    roll, pitch on the ground."""
    if not first:
        f.particles = motion.sample(f.particles, f.pf_odom_pose, odom_pose, rng)
    zrp = sensor.z_roll_pitch(f.particles)
    scores = sensor.scores(f.particles, points, zrp)
    log_l = sensor.log_likelihood(scores)
    prior = f.weights
    log_w = np.log(prior) + log_l
    f.weights = np.exp(log_w - log_w.max())
    f.weights /= f.weights.sum()
    # Recovery compares updates, whose point counts differ: the prior-weighted mean of each particle's
    # per-point likelihood exp(t s / M) (a geometric mean over its points), bounded whatever M is.
    w_avg = float(np.sum(prior * np.exp(log_l / len(points))))
    f.recovery.update(w_avg, p.recovery_alpha_slow, p.recovery_alpha_fast)
    ess = effective_sample_size(f.weights)
    bins = None
    if f.resample_every(p.resample_interval):
        bins = resample(f, p, rng, sampler)
        zrp = sensor.z_roll_pitch(f.particles)
    f.pf_odom_pose = odom_pose
    f.force_update = False
    return ess, bins, zrp


def height_above_ground(
    f: Ndt3dFilter, sensor: NdtSensorModel, ground: GroundGrid, odom_pose: np.ndarray
) -> Callable[[np.ndarray], np.ndarray]:
    """base-frame points (K, 3) -> (K,) m above the map's ground, the base at the pose odometry predicts
    (the last estimate moved by the odometry since), standing on the ground there."""
    pose = f.pose if f.map_to_odom is None else compose(f.map_to_odom, odom_pose)
    z, roll, pitch = sensor.z_roll_pitch(np.asarray(pose, dtype=float)[None])[0]
    m = pose_matrix(np.array([pose[0], pose[1], z, roll, pitch, pose[2]]))

    def height(points: np.ndarray) -> np.ndarray:
        in_map = points @ m[:3, :3].T + m[:3, 3]
        return in_map[:, 2] - ground.height_at(in_map[:, :2])

    return height

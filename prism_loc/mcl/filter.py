"""What a planar MCL filter holds between updates, and the sensor-independent steps around its sensor update.

A backend's scan / cloud update is, as nav2_amcl's laserReceived and beluga's amcl_core.hpp compose it:
  `update_due` (gate on odometry motion) -> propagate (`motion`) -> reweight (the backend's sensor model) ->
  recovery averages -> `resample` every resample_interval updates -> estimate (`clustering`) -> `map_to_odom`.
`restart` puts a new particle set in place (an initial pose, global localization). The backend subclasses
`FilterState` with what only it keeps (laser2d: convergence, scan points; ndt3d: the 6-DoF pose, the cloud).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from prism_loc.geometry import compose, inverse
from prism_loc.mcl.policies import EveryN, moved_enough
from prism_loc.mcl.recovery import AugmentedRecovery, RandomPoseSampler
from prism_loc.mcl.resample import all_near_mean, kld_resample

WAITING_MESSAGE = "waiting for initial pose"
# nav2 pf->dist_threshold: converged when every particle is this close to the mean in x and y.
CONVERGED_DISTANCE = 0.5  # m


class ResampleParams(Protocol):
    """The fields `resample` reads (declared by `prism_loc.mcl.params`)."""

    min_particles: int
    max_particles: int
    pf_err: float
    pf_z: float


@dataclass
class FilterState:
    """Everything that changes while the filter runs: what a backend's snapshot() copies."""

    particles: np.ndarray | None = None  # (N, 3) map frame
    weights: np.ndarray | None = None  # (N,) sum 1
    pf_odom_pose: np.ndarray | None = None  # (3,) odom -> base at the last update (or at the initial pose)
    force_update: bool = False  # set by a (re-)initialisation: the next measurement updates whatever the motion
    resample_every: EveryN = field(default_factory=EveryN)
    recovery: AugmentedRecovery = field(default_factory=AugmentedRecovery)
    pose: np.ndarray | None = None  # (3,) x, y, yaw of the estimate
    covariance: np.ndarray | None = None  # (3, 3)
    map_to_odom: np.ndarray | None = None  # (3,)
    stamp: float | None = None
    level: str = "OK"
    message: str = WAITING_MESSAGE
    counters: dict[str, float] = field(default_factory=dict)


def uniform_weights(count: int) -> np.ndarray:
    return np.full(count, 1.0 / count)


def restart(f: FilterState, particles: np.ndarray, stamp: float | None) -> None:
    """A new particle set, equally weighted, the recovery averages at zero (nav2 pf_init: w_slow = w_fast = 0),
    the resampling count restarted, and the next measurement forced to update (nav2's pf_init_ flag)."""
    f.particles = particles
    f.weights = uniform_weights(len(particles))
    f.recovery.reset()
    f.resample_every = EveryN()
    f.force_update = True
    f.stamp = stamp


def update_due(f: FilterState, odom_pose: np.ndarray, min_d: float, min_a: float) -> bool:
    """The first measurement after a (re-)initialisation always updates; later ones once the odometry moved."""
    if f.pf_odom_pose is None or f.force_update:
        return True
    return moved_enough(f.pf_odom_pose, odom_pose, min_d, min_a)


def resample(
    f: FilterState, params: ResampleParams, rng: np.random.Generator, random_poses: RandomPoseSampler
) -> np.ndarray:
    """Resample in place (KLD + augmented MCL's random poses), weights equal after; returns the new particles'
    KLD bins (the clustering of the estimate reuses them)."""
    fraction = f.recovery.random_fraction()
    f.particles, injected, bins = kld_resample(
        f.particles,
        f.weights,
        rng,
        min_particles=params.min_particles,
        max_particles=params.max_particles,
        pf_err=params.pf_err,
        pf_z=params.pf_z,
        random_fraction=fraction,
        random_poses=random_poses,
    )
    if fraction > 0.0:
        f.recovery.reset()
    f.counters["random_injected"] += injected
    f.weights = uniform_weights(len(f.particles))
    return bins


def converged(particles: np.ndarray, distance: float = CONVERGED_DISTANCE) -> bool:
    """nav2 pf_update_converged: every particle within `distance` m of the mean, in x and in y."""
    return all_near_mean(particles, distance)


def map_to_odom(pose: np.ndarray, odom_pose: np.ndarray | None) -> np.ndarray | None:
    """(3,) map -> odom that puts odom -> base (`odom_pose`) at the estimate `pose`: pose (-) odom_pose; None
    without an odometry pose."""
    return None if odom_pose is None else compose(pose, inverse(odom_pose))

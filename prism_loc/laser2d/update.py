"""One likelihood-field MCL measurement update of laser2d's particles, before resampling: propagate (the motion
model, not on the first update after a seed) -> reweight (the sensor model at the laser's pose on each particle)
-> the recovery averages, with nav2's handling of a zero total (pf_update_sensor)."""

from __future__ import annotations

import numpy as np

from prism_loc.geometry import compose_each
from prism_loc.laser2d.filter_state import Laser2dFilter
from prism_loc.laser2d.likelihood_field import SensorModel
from prism_loc.laser2d.params import Laser2dParams
from prism_loc.laser2d.scan import ScanBeams
from prism_loc.mcl.motion import MotionModel
from prism_loc.mcl.resample import effective_sample_size


def measurement_update(
    f: Laser2dFilter,
    p: Laser2dParams,
    motion: MotionModel,
    sensor: SensorModel,
    laser_pose: np.ndarray,
    beams: ScanBeams,
    odom_pose: np.ndarray,
    first: bool,
    rng: np.random.Generator,
) -> float:
    """The particles moved to `odom_pose` and reweighted by `beams` from the laser at `laser_pose` (x, y, yaw in
    the base). Returns the effective sample size of the new weights."""
    if not first:
        f.particles = motion.sample(f.particles, f.pf_odom_pose, odom_pose, rng)
    log_w = np.log(f.weights) + sensor.log_likelihood(compose_each(f.particles, laser_pose), beams, f.converged)
    peak = log_w.max()
    total = peak + np.log(np.sum(np.exp(log_w - peak))) if np.isfinite(peak) else peak  # log sum w_i p_i
    if np.isfinite(total):
        # nav2 averages the unnormalised weights w_i * p_i over the particles (pf_update_sensor).
        f.recovery.update(float(np.exp(total - np.log(len(log_w)))), p.recovery_alpha_slow, p.recovery_alpha_fast)
        f.weights = np.exp(log_w - total)
    else:  # nav2's "Handle zero total": every particle equally (un)likely
        f.counters["zero_likelihood_updates"] += 1
        f.weights = np.full(len(log_w), 1.0 / len(log_w))
    return effective_sample_size(f.weights)

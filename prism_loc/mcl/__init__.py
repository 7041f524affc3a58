"""Sensor-independent stages of a planar Monte Carlo localization filter, shared by the MCL backends.

Particles are (N, 3) x, y, yaw in the map frame (m, m, rad), weights (N,) summing to 1. A backend composes one
update from these stages and its own sensor model, as beluga does (beluga/algorithm/amcl_core.hpp):

- motion: odometry motion models (`MotionModel`: `sample(poses, old_odom, new_odom, rng) -> poses`);
- policies: when to update (`moved_enough`) and when to resample (`EveryN`);
- recovery: augmented MCL's w_slow / w_fast (`AugmentedRecovery`) and random poses (`RandomPoseSampler`,
  `FreeSpaceSampler`);
- kld, resample: KLD histogram bins and sample counts, low-variance + KLD-adaptive resampling, ESS;
- clustering: clusters of occupied KLD bins and the statistics of the heaviest (the estimate);
- seeding: particle clouds from a pose and its covariance, the initial pose and spread of the parameters;
- filter: the state a filter keeps between updates (`FilterState`) and the steps around the sensor update:
  `update_due`, `resample`, `converged`, `map_to_odom`, `restart`;
- frames: TF fed by /tf and odometry, and the base frame to look poses up in (`OdometryTf`);
- params: the declarations of the MCL parameters the backends share (one function per field, placed by each
  backend's parameter dataclass, which keeps its own order), and `check_particle_counts`.

The stages take plain arguments or a parameter object through a small `Protocol` naming the fields they read;
each backend owns its parameter dataclass (laser2d's `Laser2dParams`, ndt3d's `Ndt3dParams`). Nothing here imports
a backend: `tests/test_mcl_imports.py` keeps it so.
"""

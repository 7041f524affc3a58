"""Small objects that decide when the filter acts, after beluga's policies (beluga/policies/on_motion.hpp,
every_n.hpp) and nav2_amcl's amcl_node.cpp: update on motion, resample every n-th update.

Augmented MCL's recovery, which decides how many random particles a resampling injects, is `recovery.py`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.mcl.motion import odometry_delta


def moved_enough(old_odom: np.ndarray, new_odom: np.ndarray, min_d: float, min_a: float) -> bool:
    """nav2's shouldUpdateFilter: |dx| or |dy| (odom frame) above min_d, or |dyaw| above min_a."""
    d = odometry_delta(old_odom, new_odom)
    return bool(abs(d[0]) > min_d or abs(d[1]) > min_d or abs(d[2]) > min_a)


@dataclass
class EveryN:
    """True on every n-th call (nav2: `if (!(++resample_count_ % resample_interval_))`)."""

    count: int = 0

    def __call__(self, n: int) -> bool:
        self.count += 1
        return self.count % n == 0

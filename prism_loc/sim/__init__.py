"""Synthetic worlds: a generated building (Nav2 map) and a drive through it (ROS 2 MCAP) with known truth.

`simulate2d(out_dir, seed, duration, layout, scan_gap, stand_still) -> SimWorld` is the entry point;
the modules are the layout (`layout`), ray casting (`raycast`), path planning (`planner`), the true
motion (`drive`), wheel odometry (`odometry`), the lidar (`lidar`) and the log (`recording`).
"""

from typing import Any

__all__ = ["SimWorld", "simulate2d"]


def __getattr__(name: str) -> Any:
    # Lazy, so that `prism_loc.sim.raycast` alone does not load the MCAP writer and rosbags.
    if name in __all__:
        from prism_loc.sim import simulate

        return getattr(simulate, name)
    raise AttributeError(f"module 'prism_loc.sim' has no attribute {name!r}")

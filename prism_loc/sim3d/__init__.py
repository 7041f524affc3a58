"""A synthetic 3D world: a mesh (ground with a ramp, buildings, pillars, trees), its survey map and a drive.

`simulate3d(out_dir, seed, duration, gnss_outage, gnss_jump, lidar, map_voxel, scenario) -> SimWorld3d` is the
entry point, `scenario.Scenario3d` what a world varies (speeds, start in motion, IMU mount and biases, odometry yaw
drift, ramp and platform, open areas, GNSS rate, no /initialpose); the modules are the world (`world`), the true
motion (`path`), the spinning lidar (`lidar`, the only
importer of open3d), the IMU, GNSS and wheel odometry (`sensors`), the map (`survey`) and the log
(`recording`). Nothing here is imported by `prism_loc` itself: open3d and trimesh load only when asked.
"""

from typing import Any

__all__ = ["SimWorld3d", "simulate3d"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from prism_loc.sim3d import simulate

        return getattr(simulate, name)
    raise AttributeError(f"module 'prism_loc.sim3d' has no attribute {name!r}")

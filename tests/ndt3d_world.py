"""A small synthetic 3D world for the ndt3d tests, numpy only: a 20 m x 15 m walled room with pillars, crates and a
ramp up to a plateau; map points sampled on its visible surfaces; a spinning lidar ray-cast against it from the
true 6-DoF pose at each point's own time; drifting planar odometry.

The world is a list of convex polyhedra, each the half-spaces n . x <= d (rows of (4,) n_x n_y n_z d). A ray
o + t v enters a polyhedron at max over the faces it crosses inward of (d - n.o) / (n.v) and leaves at the min over
the outward ones (the slab method generalised, Kay and Kajiya 1986); the nearest entry over polyhedra is the return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.messages import Odometry, PointCloud, Transform

ROOM = (20.0, 15.0, 3.0)  # m, x y wall height
RAMP = (6.0, 12.0, 6.0, 10.0, 0.1)  # x0 x1 y0 y1 (m), slope: z = 0.1 (x - 6) on the ramp
PLATEAU = (12.0, 16.0, 6.0, 10.0, 0.6)  # x0 x1 y0 y1 z (m)
MOUNT = np.array([0.1, 0.0, 0.5])  # m, lidar origin in base_link
RINGS = np.deg2rad(np.linspace(-15.0, 15.0, 16))  # rad, elevations of a 16-ring lidar
AZIMUTHS = 720  # columns per sweep (0.5 deg)
SWEEP = 0.1  # s
RANGE_NOISE = 0.01  # m, std


def box(x0, x1, y0, y1, z0, z1) -> np.ndarray:
    return np.array(
        [[-1, 0, 0, -x0], [1, 0, 0, x1], [0, -1, 0, -y0], [0, 1, 0, y1], [0, 0, -1, -z0], [0, 0, 1, z1]], dtype=float
    )


def world() -> list[np.ndarray]:
    """The polyhedra, each (F, 4) half-space rows; the first six rows of each are its bounding box's (the ramp's
    sixth is its sloped top, whose bounding box tops out at the plateau's height)."""
    wx, wy, wh = ROOM
    x0, x1, y0, y1, slope = RAMP
    ramp_top = np.array([-slope, 0.0, 1.0, -slope * x0]) / np.hypot(slope, 1.0)  # z - slope (x - x0) <= 0
    return [
        box(-0.5, wx + 0.5, -0.5, wy + 0.5, -0.3, 0.0),  # floor
        box(-0.5, 0.0, -0.5, wy + 0.5, 0.0, wh),
        box(wx, wx + 0.5, -0.5, wy + 0.5, 0.0, wh),
        box(-0.5, wx + 0.5, -0.5, 0.0, 0.0, wh),
        box(-0.5, wx + 0.5, wy, wy + 0.5, 0.0, wh),
        box(4.0, 4.6, 3.0, 3.6, 0.0, wh),  # pillars
        box(15.0, 15.6, 3.5, 4.1, 0.0, wh),
        box(9.0, 9.6, 12.0, 12.6, 0.0, wh),
        box(17.0, 17.4, 11.0, 11.4, 0.0, wh),
        box(2.0, 3.0, 11.0, 12.5, 0.0, 0.8),  # crates and a shelf
        box(16.5, 18.0, 7.0, 8.0, 0.6, 1.2),  # on the plateau's far end
        box(7.0, 8.0, 1.0, 1.5, 0.0, 1.5),
        np.vstack([box(x0, x1, y0, y1, 0.0, slope * (x1 - x0)), ramp_top]),  # ramp: x0..x1, rising 0.1
        box(*PLATEAU[:4], 0.0, PLATEAU[4]),
    ]


def inside(polys: list[np.ndarray], points: np.ndarray, skip: int, eps: float = 1e-6) -> np.ndarray:
    """(N,) True where points lie in or on any polyhedron but `skip`."""
    hit = np.zeros(len(points), dtype=bool)
    for k, h in enumerate(polys):
        if k != skip:
            hit |= np.all(points @ h[:, :3].T <= h[:, 3] + eps, axis=1)
    return hit


def sample_map(density: float, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) float32 points on the visible faces of the world, `density` per m^2, 1 cm noise."""
    polys = world()
    out = []
    for k, h in enumerate(polys):
        lo, hi = _bounds(h)
        for f, (n, d) in enumerate(zip(h[:, :3], h[:, 3], strict=True)):
            axis = int(np.argmax(np.abs(n)))
            others = [a for a in range(3) if a != axis]
            area = np.prod(hi[others] - lo[others]) / abs(n[axis])
            count = rng.poisson(density * area)
            p = np.empty((count, 3))
            p[:, others] = lo[others] + rng.random((count, 2)) * (hi[others] - lo[others])
            p[:, axis] = (d - p[:, others] @ n[others]) / n[axis]
            rest = np.delete(h, f, axis=0)
            keep = np.all(p @ rest[:, :3].T <= rest[:, 3] + 1e-9, axis=1) & ~inside(polys, p, k)
            out.append(p[keep])
    cloud = np.concatenate(out)
    # what a scan from inside sees: not the floor's underside nor the walls' outer faces
    wx, wy, _ = ROOM
    room = (cloud[:, 2] > -0.05) & np.all((cloud[:, :2] > -0.05) & (cloud[:, :2] < [wx + 0.05, wy + 0.05]), axis=1)
    cloud = cloud[room]
    return (cloud + rng.normal(0.0, 0.01, cloud.shape)).astype(np.float32)


def _bounds(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of a polyhedron from its first six rows (a box)."""
    return np.array([-h[0, 3], -h[2, 3], -h[4, 3]]), np.array([h[1, 3], h[3, 3], h[5, 3]])


def ground(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True ground height (m) and upward unit normals (..., 3) at x, y."""
    x0, x1, y0, y1, slope = RAMP
    on_ramp = (x >= x0) & (x < x1) & (y >= y0) & (y <= y1)
    on_plateau = (x >= PLATEAU[0]) & (x < PLATEAU[1]) & (y >= PLATEAU[2]) & (y <= PLATEAU[3])
    z = np.where(on_ramp, slope * (x - x0), np.where(on_plateau, PLATEAU[4], 0.0))
    n = np.zeros(np.shape(x) + (3,))
    n[..., 0] = np.where(on_ramp, -slope, 0.0)
    n[..., 2] = 1.0
    return z, n / np.linalg.norm(n, axis=-1, keepdims=True)


def trajectory(t: np.ndarray) -> np.ndarray:
    """(K, 3) true planar pose x, y, yaw at times t (s): along the room, up the ramp onto the plateau."""
    t = np.asarray(t, dtype=float)
    x = 3.0 + 1.0 * t
    y = 8.0 + 0.8 * np.sin(0.5 * t)
    yaw = np.arctan2(0.4 * np.cos(0.5 * t), 1.0)
    return np.stack([x, y, yaw], axis=-1)


def true_pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (K, 3), rotations (K, 3, 3)) of base_link standing on the ground: z along the ground's
    normal, x the heading projected onto the ground plane (built from axes, not from Euler angles)."""
    planar = trajectory(np.atleast_1d(t))
    z, n = ground(planar[:, 0], planar[:, 1])
    heading = np.stack([np.cos(planar[:, 2]), np.sin(planar[:, 2]), np.zeros(len(planar))], axis=1)
    xb = heading - np.sum(heading * n, axis=1, keepdims=True) * n
    xb /= np.linalg.norm(xb, axis=1, keepdims=True)
    yb = np.cross(n, xb)
    return np.column_stack([planar[:, :2], z]), np.stack([xb, yb, n], axis=2)


def cast(polys: list[np.ndarray], origins: np.ndarray, dirs: np.ndarray, max_range: float = 40.0) -> np.ndarray:
    """(R,) distance to the first surface along each ray (inf: none)."""
    best = np.full(len(dirs), np.inf)
    for h in polys:
        nv = dirs @ h[:, :3].T  # (R, F)
        num = h[:, 3] - origins @ h[:, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / nv
        enter = np.where(nv < 0, t, -np.inf).max(axis=1)
        leave = np.where(nv > 0, t, np.inf).min(axis=1)
        parallel_out = np.any((nv == 0) & (num < 0), axis=1)
        hit = (enter <= leave) & (enter > 0.05) & ~parallel_out
        best = np.where(hit & (enter < best), enter, best)
    return np.where(best < max_range, best, np.inf)


@dataclass
class Sweep:
    cloud: PointCloud
    position: np.ndarray  # (3,) true base position at the stamp
    rotation: np.ndarray  # (3, 3)
    planar: np.ndarray  # (3,) true x y yaw at the stamp


def lidar_sweep(stamp: float, rng: np.random.Generator, polys: list[np.ndarray] | None = None) -> Sweep:
    """One sweep starting at `stamp`: each column fired at its own time from the true pose then; points in the
    lidar frame of that instant, times relative to the stamp (the cloud needs deskewing)."""
    polys = world() if polys is None else polys
    col = np.repeat(np.arange(AZIMUTHS), len(RINGS))
    times = col * (SWEEP / AZIMUTHS)
    az = col * (2 * np.pi / AZIMUTHS)
    el = np.tile(RINGS, AZIMUTHS)
    local = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    pos, rot = true_pose(stamp + np.arange(AZIMUTHS) * (SWEEP / AZIMUTHS))
    origins = pos[col] + np.einsum("kij,j->ki", rot[col], MOUNT)
    dirs = np.einsum("kij,kj->ki", rot[col], local)
    r = cast(polys, origins, dirs)
    ok = np.isfinite(r)
    r = r[ok] + rng.normal(0.0, RANGE_NOISE, ok.sum())
    xyz = (local[ok] * r[:, None]).astype(np.float32)
    p0, r0 = true_pose(stamp)
    cloud = PointCloud(stamp=stamp, frame_id="lidar", xyz=xyz, time=times[ok])
    return Sweep(cloud, p0[0], r0[0], trajectory(np.array([stamp]))[0])


def mount_transform() -> Transform:
    return Transform(0.0, "base_link", "lidar", MOUNT.copy(), np.array([0.0, 0.0, 0.0, 1.0]))


def drifting_odometry(times: np.ndarray, rng: np.random.Generator, scale: float = 0.02, yaw_rate_bias: float = 0.02):
    """Odometry messages (odom -> base_link, planar) integrating the true planar motion with a 2 % scale
    error, a yaw-rate bias (rad/s) and small white noise; velocities in the base frame."""
    planar = trajectory(times)
    out = [planar[0].copy()]
    pose = planar[0].copy()
    for k in range(1, len(times)):
        a, b = planar[k - 1], planar[k]
        c, s = np.cos(a[2]), np.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        fwd, side = c * dx + s * dy, -s * dx + c * dy
        dt = times[k] - times[k - 1]
        dyaw = (b[2] - a[2]) + yaw_rate_bias * dt + rng.normal(0.0, 0.002)
        fwd *= 1.0 + scale
        pose = pose + [
            np.cos(pose[2]) * fwd - np.sin(pose[2]) * side,
            np.sin(pose[2]) * fwd + np.cos(pose[2]) * side,
            dyaw,
        ]
        out.append(pose.copy())
    poses = np.array(out)
    msgs = []
    for k, t in enumerate(times):
        k0, k1 = max(k - 1, 0), min(k + 1, len(times) - 1)
        dt = times[k1] - times[k0]
        d = poses[k1] - poses[k0]
        c, s = np.cos(poses[k, 2]), np.sin(poses[k, 2])
        v = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], 0.0]) / dt
        half = 0.5 * poses[k, 2]
        msgs.append(
            Odometry(
                stamp=float(t), frame_id="odom", child_frame_id="base_link",
                position=np.array([poses[k, 0], poses[k, 1], 0.0]),
                orientation=np.array([0.0, 0.0, np.sin(half), np.cos(half)]), pose_covariance=np.zeros((6, 6)),
                linear_velocity=v, angular_velocity=np.array([0.0, 0.0, d[2] / dt]), twist_covariance=np.zeros((6, 6)),
            )
        )  # fmt: skip
    return msgs


def drive(localizer, duration: float, seed: int, on_update=None):
    """Feed `localizer` a drive of `duration` s (odometry 50 Hz, clouds 10 Hz, stamp order); returns
    [(UpdateResult, Sweep)] for every update."""
    rng = np.random.default_rng(seed)
    polys = world()
    localizer.add_transform(mount_transform(), static=True)
    odom_times = np.arange(0.0, duration + 1e-9, 0.02)
    odometry = drifting_odometry(odom_times, rng)
    cloud_times = np.arange(0.1, duration - SWEEP + 1e-9, 0.1)
    results = []
    k = 0
    for t in cloud_times:
        while k < len(odometry) and odometry[k].stamp <= t + 1e-9:
            localizer.add_odometry(odometry[k])
            k += 1
        sweep = lidar_sweep(float(t), rng, polys)
        result = localizer.add_point_cloud(sweep.cloud)
        if result is not None:
            results.append((result, sweep))
    return results

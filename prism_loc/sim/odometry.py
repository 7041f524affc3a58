"""Wheel odometry that drifts the way a differential drive's does.

Borenstein & Feng, "Measurement and correction of systematic odometry errors in mobile robots" (1996)
name the two dominant systematic errors: unequal wheel diameters (the robot curves while it believes
it drives straight: a heading error per metre) and an uncertain effective wheelbase or wheel radius (a
scale error on rotation and on translation). Both are drawn once per world. On top, each step gets a
zero-mean random error whose VARIANCE is proportional to the motion of the step (a random walk in
distance travelled and angle turned, the same whatever the step size), so a robot that stands still
gets no error at all, as its encoders do not tick.

Turning in place slips too (`TurnSlip`): the Olin TurtleBot 4's odometry, taken as the map pose, loses the scan's
fit exactly where the robot turns on the spot (../shared/data/olin-mac-turtlebot4: 12-13 s, 17-21 s, 24.9 s, 28 s,
41-46 s), where the wheels scrub sideways and the encoders count more turn than the robot made. Each in-place turn
draws its own over-count, a fraction of the angle turned, from the turn's own stream.

Wheel slip (`WheelSlip`) comes on top: short bursts in which the wheels spin or skid on a smooth floor, a
threshold, a cable. During a burst the encoders report a fraction more or less distance than the robot
moved and a turn it did not make (one wheel slipping more than the other); between bursts nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.geometry import between


@dataclass(frozen=True)
class OdometryNoise:
    translation_scale_error: tuple[float, float] = (0.005, 0.015)  # |fraction| of distance, drawn once, random sign
    heading_drift_deg_per_m: tuple[float, float] = (0.15, 0.3)  # |deg per m driven|, drawn once, random sign
    rotation_scale_error: tuple[float, float] = (0.002, 0.008)  # |fraction| of the angle turned, drawn once
    translation_walk_std: float = 0.01  # m per sqrt(m driven)
    heading_walk_std_deg: float = 0.3  # deg per sqrt(m driven)
    rotation_walk_std_deg: float = 0.5  # deg per sqrt(rad turned)

    def scaled(self, factor: float) -> OdometryNoise:
        """Every error (systematic bounds and random walks) times `factor`: 2 = twice as bad an odometry."""
        return OdometryNoise(
            translation_scale_error=(
                self.translation_scale_error[0] * factor,
                self.translation_scale_error[1] * factor,
            ),
            heading_drift_deg_per_m=(
                self.heading_drift_deg_per_m[0] * factor,
                self.heading_drift_deg_per_m[1] * factor,
            ),
            rotation_scale_error=(self.rotation_scale_error[0] * factor, self.rotation_scale_error[1] * factor),
            translation_walk_std=self.translation_walk_std * factor,
            heading_walk_std_deg=self.heading_walk_std_deg * factor,
            rotation_walk_std_deg=self.rotation_walk_std_deg * factor,
        )


@dataclass(frozen=True)
class WheelSlip:
    """Bursts of odometry error: a Poisson process of `bursts_per_minute`, each lasting `duration_s`."""

    bursts_per_minute: float = 2.0
    duration_s: tuple[float, float] = (0.3, 1.0)  # s, uniform
    translation_error: tuple[float, float] = (0.1, 0.3)  # |fraction| of the distance over- or under-reported
    turn_rate_error_deg_s: tuple[float, float] = (3.0, 8.0)  # |deg/s| of phantom turn while moving

    def bursts(self, duration: float, rng: np.random.Generator) -> np.ndarray:
        """(K, 4) start s, end s, translation fraction (signed), phantom turn rate rad/s (signed)."""
        out = []
        t = 0.0
        rate = self.bursts_per_minute / 60.0  # 1/s
        while rate > 0.0:
            t += float(rng.exponential(1.0 / rate))
            if t >= duration:
                break
            length = float(rng.uniform(*self.duration_s))
            scale = float(rng.choice([-1.0, 1.0]) * rng.uniform(*self.translation_error))
            turn = float(rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(*self.turn_rate_error_deg_s)))
            out.append((t, t + length, scale, turn))
            t += length
        return np.array(out, dtype=float).reshape(-1, 4)


IN_PLACE_SPEED = 0.02  # m/s: slower than this while turning is "in place" (the planner's turns are at 0)


@dataclass(frozen=True)
class TurnSlip:
    """Each in-place turn's reported angle is (1 + f) times the true one, f uniform in `fraction` per turn."""

    fraction: tuple[float, float] = (0.0, 0.0)

    def scale(self, dist: np.ndarray, turn: np.ndarray, step: float, rng: np.random.Generator) -> np.ndarray:
        """(N,) extra fraction of each step's turn: f of its in-place turn, 0 elsewhere; one draw per turn."""
        in_place = (turn > 0.0) & (dist < IN_PLACE_SPEED * step)
        starts = in_place & ~np.concatenate([[False], in_place[:-1]])
        turn_id = np.cumsum(starts) - 1  # which in-place turn a step belongs to
        draws = rng.uniform(*self.fraction, size=int(starts.sum()))
        return np.where(in_place, draws[np.maximum(turn_id, 0)] if len(draws) else 0.0, 0.0)


@dataclass
class DriftingOdometry:
    pose: np.ndarray  # (N, 3) odom -> base_footprint, starting at (0, 0, 0); yaw continuous
    v: np.ndarray  # (N,) m/s reported forward speed over [t_k, t_k+1)
    w: np.ndarray  # (N,) rad/s reported turn rate
    translation_scale: float  # the drawn systematic errors, for tests and the summary
    heading_drift_per_m: float  # rad / m
    rotation_scale: float


def simulate_odometry(
    truth: np.ndarray,
    step: float,
    rng: np.random.Generator,
    noise: OdometryNoise | None = None,
    slip_bursts: np.ndarray | None = None,
    turn_slip: TurnSlip | None = None,
    turn_rng: np.random.Generator | None = None,
) -> DriftingOdometry:
    """Integrate the true per-step motion of `truth` (N, 3), every `step` s, with drift; vectorised.

    `slip_bursts` (K, 4) from `WheelSlip.bursts`: in each, the reported distance is off by its fraction and a
    phantom turn at its rate is added wherever the robot moves (a slipping wheel turns without the robot).
    `turn_slip`: the in-place turns' over-count, drawn from `turn_rng` (its own stream: `rng` draws what it always
    drew, so a world without turn slip is the world it was).
    """
    noise = noise or OdometryNoise()
    n = len(truth)

    def signed(bounds: tuple[float, float]) -> float:
        return float(rng.choice([-1.0, 1.0]) * rng.uniform(*bounds))

    scale = signed(noise.translation_scale_error)
    drift = np.deg2rad(signed(noise.heading_drift_deg_per_m))
    rot_scale = signed(noise.rotation_scale_error)
    delta = between(truth[:-1], truth[1:])  # (N-1, 3) true motion of each step in the robot frame
    delta[:, 2] = np.diff(truth[:, 2])  # keep the continuous yaw difference, not a wrapped one
    delta[np.all(truth[1:] == truth[:-1], axis=1)] = 0.0  # between(a, a) may leave 1e-17 of rounding
    dist = np.hypot(delta[:, 0], delta[:, 1])
    turn = np.abs(delta[:, 2])
    slip_scale = np.zeros(n - 1)
    slip_turn = np.zeros(n - 1)
    if slip_bursts is not None and len(slip_bursts):
        t = np.arange(n - 1) * step
        for start, end, fraction, rate in slip_bursts:  # once per burst
            inside = (t >= start) & (t < end) & (dist > 0.0)
            slip_scale[inside] = fraction
            slip_turn[inside] = rate * step
    turn_scale = np.zeros(n - 1)
    if turn_slip is not None and turn_rng is not None:
        turn_scale = turn_slip.scale(dist, turn, step, turn_rng)
    walk = rng.standard_normal((n - 1, 3))
    dx = delta[:, 0] * (1.0 + scale + slip_scale) + noise.translation_walk_std * np.sqrt(dist) * walk[:, 0]
    dy = delta[:, 1] * (1.0 + scale + slip_scale)
    dyaw = (
        delta[:, 2] * (1.0 + rot_scale + turn_scale)
        + slip_turn
        + drift * dist
        + np.deg2rad(noise.heading_walk_std_deg) * np.sqrt(dist) * walk[:, 1]
        + np.deg2rad(noise.rotation_walk_std_deg) * np.sqrt(turn) * walk[:, 2]
    )
    # Compose the steps: heading first (a running sum), then positions rotated by the heading before each step.
    yaw = np.concatenate([[0.0], np.cumsum(dyaw)])
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    x = np.concatenate([[0.0], np.cumsum(c * dx - s * dy)])
    y = np.concatenate([[0.0], np.cumsum(s * dx + c * dy)])
    # The reported twist: wheel speeds with the systematic errors, without the random walk (a controller
    # averages encoder ticks; the walk is what accumulates between the poses).
    v = np.append(delta[:, 0] * (1.0 + scale + slip_scale) / step, 0.0)
    w = np.append((delta[:, 2] * (1.0 + rot_scale + turn_scale) + slip_turn + drift * dist) / step, 0.0)
    return DriftingOdometry(np.stack([x, y, yaw], axis=-1), v, w, scale, drift, rot_scale)

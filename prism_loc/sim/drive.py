"""The true motion of the simulated robot: a differential drive following planned paths between rooms.

The controller drives towards the next path vertex, stopping to turn in place when the heading is off
by more than TURN_IN_PLACE_RAD (how a cautious indoor robot takes a door), and at every room it visits
it turns in place to look around. Velocity and acceleration limits keep the motion smooth; the state is
integrated exactly for a unicycle (Thrun et al. eq. 5.9) at STEP_S, fine enough that interpolating the
truth at a laser beam's time is exact to well below the range noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prism_loc.geometry import wrap_angle
from prism_loc.sim.layout import Building
from prism_loc.sim.planner import Planner

STEP_S = 1.0 / 300.0  # s, integration step; /odom and /ground_truth (30 Hz) take every 10th state
MAX_SPEED = 0.5  # m/s
MAX_TURN_RATE = 1.0  # rad/s
MAX_ACCEL = 0.5  # m/s^2
MAX_TURN_ACCEL = 2.0  # rad/s^2
PLAN_CLEARANCE_M = 0.4  # m; the trajectory must stay >= 0.3 m from walls, this leaves 0.1 m for tracking
TURN_IN_PLACE_RAD = 0.35  # rad: larger heading errors are turned away before driving on
VERTEX_REACHED_M = 0.03  # m
LOOK_AROUND_RAD = (0.5 * np.pi, 1.5 * np.pi)  # rad, range of the turn in place at each visited room
GOAL_CLEARANCE_M = 0.8  # m of room around a goal inside a room
NEAREST_ROOMS = 3  # the next room is drawn among this many nearest ones: more rooms per minute


@dataclass
class Drive:
    """The true base_footprint trajectory in the map frame, sampled every STEP_S from t = 0."""

    t: np.ndarray  # (N,) s since the start of the log
    pose: np.ndarray  # (N, 3) x, y, yaw (yaw continuous, not wrapped)
    v: np.ndarray  # (N,) m/s, commanded forward speed held over [t_k, t_k+1)
    w: np.ndarray  # (N,) rad/s, commanded turn rate held over [t_k, t_k+1)
    visited: list[str]  # rooms reached, in order
    skipped: list[str]  # rooms with no reachable place, or no path from where the robot was

    def at(self, times: np.ndarray) -> np.ndarray:
        """(..., 3) poses interpolated at `times` (s since start), yaw wrapped to [-pi, pi)."""
        times = np.asarray(times, dtype=float)
        out = np.stack([np.interp(times, self.t, self.pose[:, k]) for k in range(3)], axis=-1)
        out[..., 2] = wrap_angle(out[..., 2])
        return out


def room_goal(building: Building, planner: Planner, reachable: np.ndarray, name: str) -> np.ndarray | None:
    """The reachable point nearest the middle of a room with GOAL_CLEARANCE_M of room (world xy), or None.

    The middle of the room's rectangle draws the robot well inside, past the door; asking for more room
    than the planner's minimum keeps it off the furniture. Rooms too cramped for that take their roomiest
    reachable point.
    """
    r0, c0, r1, c1 = building.room(name).box
    clearance = np.where(reachable[r0:r1, c0:c1], planner.clearance[r0:r1, c0:c1], -1.0)
    if clearance.max() < planner.min_clearance:
        return None
    roomy = np.argwhere(clearance >= min(GOAL_CLEARANCE_M, clearance.max()))
    middle = np.array([(r1 - r0) / 2.0, (c1 - c0) / 2.0])
    nearest = roomy[int(np.argmin(np.sum((roomy - middle) ** 2, axis=1)))]  # first minimum: deterministic
    return building.grid.cell_to_world(nearest + np.array([r0, c0]))


def _goal_sequence(building: Building, goals: dict[str, np.ndarray], rng: np.random.Generator):
    """The route first, then one of the NEAREST_ROOMS rooms nearest to the current one that was not
    among the last two visited (no ping-pong between two rooms)."""
    recent = [building.start_room]
    for name in building.route:
        yield name
        recent.append(name)
    while True:
        current = recent[-1]
        others = [n for n in goals if n not in recent[-2:]] or [n for n in goals if n != current]
        distance = [float(np.hypot(*(goals[n] - goals[current]))) for n in others]
        nearest = [others[i] for i in np.argsort(distance, kind="stable")[:NEAREST_ROOMS]]
        recent.append(nearest[int(rng.integers(len(nearest)))])
        yield recent[-1]


def simulate_drive(
    building: Building, duration: float, stand_still: float, rng: np.random.Generator, extra: float = 0.5
) -> Drive:
    """Drive for `duration` + `extra` s (the extra covers the last scan's beams), standing still first."""
    planner = Planner(building.grid, PLAN_CLEARANCE_M)
    everywhere = np.ones(building.grid.data.shape, bool)
    start_xy = room_goal(building, planner, everywhere, building.start_room)
    reachable = planner.reachable(start_xy)
    goals = {r.name: room_goal(building, planner, reachable, r.name) for r in building.rooms}
    skipped = [name for name, goal in goals.items() if goal is None]
    goals = {name: goal for name, goal in goals.items() if goal is not None}
    steps = int(np.ceil((duration + extra) / STEP_S)) + 1
    pose = np.zeros((steps, 3))
    v_cmd = np.zeros(steps)
    w_cmd = np.zeros(steps)
    x, y, yaw = float(start_xy[0]), float(start_xy[1]), float(rng.uniform(-np.pi, np.pi))
    v = w = 0.0
    sequence = _goal_sequence(building, goals, rng)
    visited: list[str] = [building.start_room]
    path: np.ndarray | None = None
    vertex = 0
    turn_target: float | None = None
    for k in range(steps):  # the controller is sequential in time; this is not a per-point loop
        pose[k] = x, y, yaw
        t = k * STEP_S
        want_v = want_w = 0.0
        if t >= stand_still:
            if path is None and turn_target is None:
                name = next(sequence)
                path = planner.path(np.array([x, y]), goals[name])
                (skipped if path is None else visited).append(name)  # None: stay put, try the next room
                vertex = 1
            if turn_target is not None:
                error = turn_target - yaw
                want_w = np.clip(2.0 * error, -MAX_TURN_RATE, MAX_TURN_RATE)
                if abs(error) < 0.01 and abs(w) < 0.05:
                    turn_target = None
            elif path is not None:
                dx, dy = path[vertex, 0] - x, path[vertex, 1] - y
                dist = float(np.hypot(dx, dy))
                if dist < VERTEX_REACHED_M:
                    vertex += 1
                    if vertex == len(path):
                        path = None
                        turn_target = yaw + rng.choice([-1.0, 1.0]) * rng.uniform(*LOOK_AROUND_RAD)
                else:
                    error = float(wrap_angle(np.arctan2(dy, dx) - yaw))
                    want_w = float(np.clip(2.5 * error, -MAX_TURN_RATE, MAX_TURN_RATE))
                    if abs(error) < TURN_IN_PLACE_RAD:
                        # Slow down before a vertex, to a stop unless the path carries straight on.
                        straight_on = False
                        if vertex + 1 < len(path):
                            d1 = path[vertex] - path[vertex - 1]
                            d2 = path[vertex + 1] - path[vertex]
                            bend = abs(wrap_angle(np.arctan2(d2[1], d2[0]) - np.arctan2(d1[1], d1[0])))
                            straight_on = bend < TURN_IN_PLACE_RAD / 2
                        brake = np.sqrt(2.0 * MAX_ACCEL * dist) * 0.8 + 0.03
                        want_v = MAX_SPEED if straight_on else min(MAX_SPEED, brake)
                        want_v *= np.cos(error)
        v += float(np.clip(want_v - v, -MAX_ACCEL * STEP_S, MAX_ACCEL * STEP_S))
        w += float(np.clip(want_w - w, -MAX_TURN_ACCEL * STEP_S, MAX_TURN_ACCEL * STEP_S))
        if t < stand_still:
            v = w = 0.0
        v_cmd[k], w_cmd[k] = v, w
        # Exact unicycle step (Thrun et al. eq. 5.9) written as a chord, which stays exact for w -> 0:
        # length 2 v/w sin(w dt / 2) = v dt sinc(w dt / 2 pi), at the mean heading of the step.
        chord = v * STEP_S * float(np.sinc(w * STEP_S / (2.0 * np.pi)))
        x += chord * np.cos(yaw + 0.5 * w * STEP_S)
        y += chord * np.sin(yaw + 0.5 * w * STEP_S)
        yaw += w * STEP_S
    return Drive(np.arange(steps) * STEP_S, pose, v_cmd, w_cmd, visited, skipped)

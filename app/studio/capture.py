"""A Frame captured from a Session: the one place that decides what a frame holds, for the studio and `record`.

Called on the thread that owns the Session (the studio's replay thread, or `record`'s own loop). It copies
what it takes, so the frame can be drawn on another thread while the Session moves on.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from app.studio.frame import Frame, as_path, history_from_arrays


class ReplaySettings(Protocol):
    """What a frame shows of the replay clock: the studio's `ReplayController`, or `record`'s fixed settings."""

    playing: bool
    speed: float
    rate: float  # log seconds per wall second, measured
    loop: bool
    seeking_to: float | None  # log s a seek is replaying to, else None


@dataclasses.dataclass
class FixedReplay:
    """Replay settings that do not change: a headless recording plays at `speed` from start to end."""

    playing: bool = True
    speed: float = 1.0
    rate: float = 0.0
    loop: bool = False
    seeking_to: float | None = None


def copy_state(state: Any) -> Any:
    """A copy of the arrays of an EstimatorState, so drawing never races the filter's in-place updates."""
    changes = {
        f.name: np.array(v) for f in dataclasses.fields(state) if isinstance(v := getattr(state, f.name), np.ndarray)
    }
    changes["diagnostics"] = dict(state.diagnostics or {})
    # drawables by kind: {"cloud": {"points": ..., "values": ...}, ...}, copied array by array as the fields are
    if getattr(state, "drawables", None) is not None:
        changes["drawables"] = {
            kind: {k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in (parts or {}).items()}
            for kind, parts in state.drawables.items()
        }
    return dataclasses.replace(state, **changes)


def backend_capabilities(name: Any) -> frozenset[str]:
    """What backend `name` declares it can do (e.g. "particles"), so a layer is offered before it has drawn."""
    from prism_loc.backends import backend_spec
    from prism_loc.errors import UserError

    try:
        return backend_spec(name).capabilities if isinstance(name, str) else frozenset()
    except UserError:
        return frozenset()


def capture_frame(
    session: Any, replay: ReplaySettings, error: str = "", companion: Any = None, view_height_m: float | None = None
) -> Frame:
    """The frame of `session` now (None: an empty frame with the replay settings), with the page's `error` and the
    height its view shows (`Frame.view_height_m`).

    `companion`: the A/B `Companion` (its `session` and `name`), whose frame goes to `frame.b`; None: no B.
    """
    frame = Frame(playing=replay.playing, speed=replay.speed, rate=replay.rate, loop=replay.loop, error=error)
    frame.view_height_m = view_height_m
    frame.seeking_to = getattr(replay, "seeking_to", None)
    if session is None:
        return frame
    frame.time, frame.start, frame.end, frame.done = session.time, session.start, session.end, session.done
    frame.grid = session.grid if hasattr(session.grid, "data") else None
    frame.map_cloud = getattr(session.grid, "xyz", None)
    measurement_field = getattr(session.estimator, "measurement_field", None)
    frame.measurement_field = measurement_field() if measurement_field is not None else None
    frame.state = copy_state(session.state())  # the estimator's, with the log's skipped messages folded in
    frame.history = history_from_arrays(session.update_arrays())
    h = frame.history
    frame.estimate_path = np.column_stack([h["t"], h["x"], h["y"], h["yaw"]])
    frame.odometry_path = as_path(session.odometry_path())
    frame.reference_path = as_path(session.reference_path())
    # x y yaw of each seed (a 6-DoF one, x y z roll pitch yaw, drawn by its planar part)
    frame.seeds = [np.asarray(e.payload[0])[[0, 1, -1]] for e in session.events if e.kind == "initial_pose"]
    frame.params = getattr(session, "params_in_effect", None)
    frame.capabilities = backend_capabilities(getattr(session, "backend", None))
    if hasattr(session, "diagnostics"):  # the seed's status and its per-second levels (prism_loc.diagnostics)
        frame.diagnostic, frame.diagnostic_timeline = session.diagnostics(), session.diagnostic_timeline()
    link = getattr(session, "live", None)
    if link is not None:
        from prism_loc.live.status import live_status

        frame.live = live_status(link)
    if companion is not None:
        frame.b = capture_frame(companion.session, replay, view_height_m=view_height_m)  # the same view
        frame.b.label = companion.name
    return frame

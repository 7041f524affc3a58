"""A/B in the studio: a second Session (B) over A's log with its own parameters, kept in step with A.

B is opened on A's log, map, backend, topics and seed, and `Companion.follow(a)` brings it to A's state of the
timeline: A's user events that are not parameters (initial poses, global localization starts) mirrored, A's seed,
A's clock. The replay thread calls `follow` after every action and seek and `follow_clock` after every message A
steps, so B runs the same messages and the same events as A, only with B's parameters: seeks and re-runs move both.
B's parameter events are its own (A's tuning never reaches it).

`ABCompare` holds the studio's actions (load B, B = copy of A, swap, adopt B, clear); each runs on the replay
thread, the only one touching either Session. Pure app logic: no viser here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.studio import params_io
from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.replay.session import Session

MIRRORED = ("initial_pose", "global_localization")  # A's events B gets too; "params" events stay each one's own


def _event_key(event: Any) -> tuple:
    payload = event.payload
    parts = () if payload is None else tuple(np.asarray(p, dtype=float).tobytes() for p in payload)
    return (event.kind, float(event.stamp), parts)


def open_companion(a: Session, params: Any) -> Session:
    """B: a Session over A's log, map, backend, topics and seed with `params`, not yet on A's timeline."""
    P.validate(params, source="B")
    return Session(
        a.log_path,
        grid=a.grid,
        backend=a.backend,
        params=params,
        seed=a.seed,
        topics={role: topic for role, topic in a.topics.items() if topic is not None},  # A's, as resolved
        use_log_initial_pose=a.use_log_initial_pose,
        snapshot_interval=a.snapshot_interval,
        reorder_window=a.reorder_window,
    )


class Companion:
    """B beside A: `session` (B's Session) and `name` (what B's parameters came from)."""

    def __init__(self, session: Session, name: str) -> None:
        self.session = session
        self.name = name

    def follow(self, a: Session) -> None:
        """B on A's events (the mirrored kinds), seed and clock; B's results equal a run of B alone with them."""
        b = self.session
        wanted = [e for e in a.events if e.kind in MIRRORED]
        have = [_event_key(e) for e in b.events if e.kind in MIRRORED]
        keys = [_event_key(e) for e in wanted]
        if have != keys:
            if _is_subsequence(have, keys):
                for event, key in zip(wanted, keys, strict=True):
                    if key not in have:
                        self._post(event)  # B replays from before it if it is in B's past
            else:  # B has an event A no longer has: rebuild B's timeline from A's
                own = [e for e in b.events if e.kind not in MIRRORED]
                b.events[:] = sorted([*own, *wanted], key=lambda e: e.stamp)
                b.restart()
        if b.seed != a.seed:
            b.restart(seed=a.seed)
        if b.time != a.time:
            b.seek(a.time)  # forwards from B's state, or from the snapshot before A's time

    def follow_clock(self, a: Session) -> None:
        """After A stepped: B processes what A's step passed (everything up to A's clock)."""
        b = self.session
        if b.time < a.time:
            b.run_until(a.time)
        elif b.time > a.time:
            b.seek(a.time)

    def _post(self, event: Any) -> None:
        b = self.session
        if event.kind == "initial_pose":
            pose, covariance = event.payload
            b.post_initial_pose(pose, covariance, event.stamp)
        elif event.kind == "global_localization":
            b.start_global_localization(event.stamp)


def _is_subsequence(part: list, whole: list) -> bool:
    items = iter(whole)
    return all(any(x == y for y in items) for x in part)


def differences(a: Any, b: Any) -> list[str]:
    """`name a -> b` for each parameter on which two sets of one type disagree, in spec order."""
    if a is None or b is None or type(a) is not type(b):
        return []
    return [
        f"{i.name} {getattr(a, i.name)!r} -> {getattr(b, i.name)!r}"
        for i in P.spec(a)
        if getattr(a, i.name) != getattr(b, i.name)
    ]


class ABCompare:
    """The A/B actions of the studio; B lives in `studio.controller.companion` (None: A alone, as without A/B)."""

    def __init__(self, studio: Any) -> None:
        self.studio = studio
        self.controller = studio.controller

    def load_b_bytes(self, name: str, content: bytes) -> Any:
        """An uploaded parameter file (ours or nav2's) as B; refused before anything changes when it does not load."""
        try:
            if self.studio.params is None:
                raise UserError("no data set is open: open a map and a log under Data first")
            params = params_io.load_params_bytes(self.studio.source.backend, name, content)
        except UserError as exc:
            self.studio.show_error(str(exc))
            return None
        return self.load_b(params, params_io.display_name(name))

    def copy_a_to_b(self) -> Any:
        """B starts as the parameters A runs with now (the panel's), to be changed by loading or adopting."""
        with self.studio.lock:
            params = self.studio.params
        if params is None:
            self.studio.show_error("no data set is open: open a map and a log under Data first")
            return None
        return self.load_b(params, "copy of A")

    def load_b(self, params: Any, name: str) -> Any:
        def action(a: Any) -> Any:
            if a is None:
                raise UserError("no data set is open: open a map and a log under Data first")
            companion = Companion(open_companion(a, params), name)
            companion.follow(a)  # B runs from the start to A's time, on A's events
            self.controller.companion = companion
            self.studio.notify("B loaded", f"{name}: runs beside A from the same seed; drawn in lime")
            return companion

        return self.controller.post(action)

    def swap(self) -> Any:
        """B becomes A (its parameters in the Tuning panel) and A becomes B."""

        def action(a: Any) -> None:
            companion = self._companion()
            companion.session, self.controller.session = a, companion.session
            companion.name = "A before the swap"
            self.studio.show_params_in_effect(self.controller.session.params_in_effect)
            self.studio.notify("Swapped", "B is A now, and A is B")

        return self.controller.post(action)

    def adopt_b(self) -> Any:
        """A takes B's parameters (and B's run so far, which is A's log and events under them); B is cleared."""

        def action(_a: Any) -> None:
            companion = self._companion()
            self.controller.session, self.controller.companion = companion.session, None
            self.studio.show_params_in_effect(companion.session.params_in_effect)
            self.studio.notify("Adopted B", f"A runs with {companion.name}'s parameters; B cleared")

        return self.controller.post(action)

    def clear_b(self) -> Any:
        def action(_a: Any) -> None:
            self.controller.companion = None
            self.studio.notify("B cleared", "A runs alone")

        return self.controller.post(action)

    def _companion(self) -> Companion:
        companion = self.controller.companion
        if companion is None:
            raise UserError("A/B: no B loaded (load a parameter file as B, or B = copy of A)")
        return companion

"""One trial's runs: a parameter set over every log and K seeds, each replayed as `evaluate` replays it (the same
`open_session`, the same metrics through `compute_metrics`), but without writing files.

A session is opened once per log and restarted for each run (`Session.restart(seed, params)`: a fresh estimator,
the same map and reader), so a trial costs the replays alone. `--initial-pose` is re-posted at every restart:
its covariance comes from the run's own initial_std_*, which may be tuned.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prism_loc import params as P
from prism_loc.errors import UserError
from prism_loc.evaluation.session_metrics import session_metrics
from prism_loc.replay.open_session import open_session
from prism_loc.replay.session import Session
from prism_loc.tuning.objective import RunScore, failed, run_score

RVIZ_SEED_STD = (0.5, 0.5, np.pi / 12)  # m, m, rad: RViz's 2D Pose Estimate, for a backend without initial_std_*


def seed_covariance(params: Any) -> np.ndarray:
    """(3, 3) covariance of a pose the user gives: the backend's initial_std_* (x, y, yaw), else RViz's."""
    names = ("initial_std_x", "initial_std_y", "initial_std_yaw")
    return np.diag(np.square([getattr(params, n, d) for n, d in zip(names, RVIZ_SEED_STD, strict=True)]))


@dataclass
class Runs:
    """Sessions over `logs` (opened with the base params), ready to replay any parameter set."""

    logs: Sequence[str]
    map_path: str | None
    backend: str
    base: Any
    topics: dict[str, str] = field(default_factory=dict)
    global_localization: bool = False
    initial_pose: Sequence[float] | None = None  # x, y, yaw (m, m, rad), as evaluate's --initial-pose
    _sessions: dict[str, Session] = field(default_factory=dict, init=False, repr=False)

    def session(self, log: str) -> Session:
        if log not in self._sessions:
            session = open_session(
                log,
                map_path=self.map_path,
                backend=self.backend,
                params=self.base,
                topics=dict(self.topics),
                global_localization=self.global_localization,
            )
            session.snapshot_interval = math.inf  # each trial replays from the start, never seeks: no snapshots
            if session.topics.get("reference") is None:
                raise UserError(f"{log}: no reference topic to score against (give --reference TOPIC)")
            self._sessions[log] = session
        return self._sessions[log]

    def open_all(self) -> None:
        """Open every log now: a missing topic or a bad file is the user's error before the first trial."""
        for log in self.logs:
            self.session(log)

    def metrics(self, log: str, params: Any, seed: int) -> dict[str, Any]:
        """evaluate's metrics (without its files) of one replay of `log` with `params` and `seed`."""
        session = self.session(log)
        if self.global_localization:
            params = P.replace(params, source="--global", global_localization_at_start=True)
        session.restart(seed=seed, params=params, keep_events=False)
        if self.initial_pose is not None:
            x, y, yaw = self.initial_pose
            session.post_initial_pose(np.array([x, y, yaw]), seed_covariance(params), session.start)
        session.run_to_end()
        metrics = session_metrics(session)  # evaluate's, relocalization and time to converge included
        state = session.state()
        metrics["final_state"] = {"level": state.level, "message": state.message}
        return metrics

    def score(self, params: Any, seeds: Sequence[int], objectives: Sequence[str]) -> list[tuple[str, int, RunScore]]:
        """(log name, seed, score) of every run; a UserError in a run is that run's failure, with its message."""
        scores = []
        for log in self.logs:
            for seed in seeds:
                try:
                    score = run_score(self.metrics(log, params, seed), objectives)
                except UserError as exc:
                    score = failed(f"error: {exc}", objectives)
                scores.append((Path(log).name, int(seed), score))
        return scores

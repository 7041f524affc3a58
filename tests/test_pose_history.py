"""`PoseHistory.at`: the two entries around a query in a history in stamp order, against the whole path's
interpolation (what it computed before issue 22), to the bit."""

from __future__ import annotations

import math

import numpy as np

from prism_loc.evaluation.history import PoseHistory


def _whole_path_at(history: PoseHistory, stamp: float) -> np.ndarray | None:
    """PoseHistory.at as it was: the whole path's interpolation at the clamped stamp."""
    path = history.path()
    if len(path) == 0:
        return None
    clamped = min(max(float(stamp), path.stamps[0]), path.stamps[-1])
    return path.interpolate(np.array([clamped]), max_gap=math.inf)[0][0]


def test_pose_history_at_gives_the_whole_paths_numbers_through_appends_cuts_and_restores():
    rng = np.random.default_rng(2)
    history = PoseHistory()
    checked = {"sorted": 0, "unsorted": 0, "one row": 0}
    stamp = 0.0
    for step in range(400):
        action = rng.uniform()
        if action < 0.75:
            # mostly increasing stamps, a repeated one now and then and, rarely, one from the past
            stamp += rng.choice([0.02, 0.0, -0.5], p=[0.9, 0.07, 0.03])
            yaw = rng.choice([rng.uniform(-np.pi, np.pi), np.pi - 1e-3, -np.pi + 1e-3, -np.pi])  # across the wrap too
            history.add(stamp, np.r_[rng.normal(size=2), yaw])
        elif action < 0.85:
            history.truncate(int(rng.integers(0, len(history) + 1)))  # a seek back
        elif action < 0.95:
            history.truncate(int(rng.integers(len(history), history.capacity + 1)))  # a snapshot ahead restored
        else:
            history.discard_after(int(rng.integers(0, history.capacity + 1)))
        stamps = history.path().stamps
        checked["unsorted" if np.any(np.diff([s for s, _, _ in history.items()]) < 0) else "sorted"] += 1
        for query in [*rng.uniform(-1.0, stamp + 1.0, 3), *stamps[:2], *stamps[-2:], math.nan]:
            expected = _whole_path_at(history, query)
            got = history.at(query)
            same = (got is None) if expected is None else np.array_equal(got, expected, equal_nan=True)
            assert same, (step, query, got, expected)
            if expected is not None and len(history) == 1:
                checked["one row"] += 1
    assert PoseHistory().at(1.0) is None
    assert min(checked["sorted"], checked["unsorted"]) > 50  # both ways of answering were exercised
    assert checked["one row"] > 0  # and a path of one row (a NaN query matches nothing there)

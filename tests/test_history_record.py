"""`Record`, the bounded table an estimator keeps in its own state (fusion3d's corrections and samples): order,
capacity, and copies that share only what is sealed read-only. `PoseHistory.at`'s two-entry interpolation against
the whole path's."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from prism_loc.evaluation.history import PoseHistory, Record


def test_a_record_keeps_rows_in_order_seals_full_chunks_and_drops_the_oldest_beyond_its_capacity():
    record = Record(("stamp", "value"), capacity=8, chunk=4)
    for k in range(6):
        record.append(float(k), 10.0 * k)
    assert len(record) == 6 and record.appended == 6
    np.testing.assert_array_equal(record.arrays()["value"], 10.0 * np.arange(6))
    assert not record.arrays()["stamp"].flags.writeable
    for k in range(6, 13):  # 13 rows: chunks [0-3] [4-7] [8-11] sealed, 12 open; over 8 the oldest chunk goes
        record.append(float(k), 10.0 * k)
    assert len(record) == 9 and record.dropped == 4 and record.appended == 13
    np.testing.assert_array_equal(record.arrays()["stamp"], np.arange(4, 13))
    with pytest.raises(ValueError, match="3 values for the 2 columns"):
        record.append(1.0, 2.0, 3.0)


def test_a_copy_of_a_record_shares_only_its_sealed_chunks_and_behaves_as_a_full_copy():
    record = Record(("stamp",), capacity=100, chunk=4)
    for k in range(6):
        record.append(float(k))
    twin = copy.deepcopy(record)
    assert twin._sealed[0] is record._sealed[0]  # sealed: shared, read-only
    assert twin._open is not record._open
    twin.append(100.0)
    record.append(6.0)
    np.testing.assert_array_equal(record.arrays()["stamp"], np.arange(7))
    np.testing.assert_array_equal(twin.arrays()["stamp"], [0, 1, 2, 3, 4, 5, 100])
    for k in range(7, 12):  # the original seals its second chunk; the copy's stays its own
        record.append(float(k))
    np.testing.assert_array_equal(twin.arrays()["stamp"], [0, 1, 2, 3, 4, 5, 100])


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
    checked = {"sorted": 0, "unsorted": 0}
    stamp = 0.0
    for step in range(400):
        action = rng.uniform()
        if action < 0.75:
            # mostly increasing stamps, a repeated one now and then and, rarely, one from the past
            stamp += rng.choice([0.02, 0.0, -0.5], p=[0.9, 0.07, 0.03])
            history.add(stamp, np.r_[rng.normal(size=2), rng.uniform(-np.pi, np.pi)])
        elif action < 0.85:
            history.truncate(int(rng.integers(0, len(history) + 1)))  # a seek back
        elif action < 0.95:
            history.truncate(int(rng.integers(len(history), history.capacity + 1)))  # a snapshot ahead restored
        else:
            history.discard_after(int(rng.integers(0, history.capacity + 1)))
        stamps = history.path().stamps
        checked["unsorted" if np.any(np.diff([s for s, _, _ in history.items()]) < 0) else "sorted"] += 1
        for query in [*rng.uniform(-1.0, stamp + 1.0, 3), *stamps[:2], *stamps[-2:]]:
            expected = _whole_path_at(history, query)
            got = history.at(query)
            assert (got is None) if expected is None else np.array_equal(got, expected), (step, query)
    assert PoseHistory().at(1.0) is None
    assert min(checked.values()) > 50  # both ways of answering were exercised

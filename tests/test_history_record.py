"""`Record`, the bounded table an estimator keeps in its own state (fusion3d's corrections and samples): order,
capacity, and copies that share only what is sealed read-only."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from prism_loc.evaluation.history import Record, StampHistory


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


def test_stamp_history_extends_its_sorted_array_and_equals_sorting_the_view_through_truncates_and_rewrites():
    rng = np.random.default_rng(5)
    history, stamps = StampHistory(), []  # `stamps`: the view as a plain list, the reference
    t = 0.0
    for step in range(400):
        action = rng.integers(0, 20)
        if action < 16:  # mostly in order, as a log delivers them; now and then an older stamp
            t += float(rng.uniform(0.0, 0.2))
            stamp = t if action < 14 else t - float(rng.uniform(0.0, 3.0))
            history.add(stamp)
            stamps.append(stamp)
        elif action < 18 and len(history):  # a seek back: the view shrinks, the next adds overwrite
            length = max(0, len(history) - int(rng.integers(0, 8)))
            history.truncate(length)
            stamps = stamps[:length]
        elif action == 18 and len(history):
            length = max(0, len(history) - int(rng.integers(0, 8)))
            history.discard_after(length)
            stamps = stamps[:length]
        if step % 3 == 0 or action >= 16:
            np.testing.assert_array_equal(history.arrays(), np.sort(np.array(stamps, dtype=float)))
    assert len(history) == len(stamps) > 20

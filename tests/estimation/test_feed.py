"""The reorder window: inputs leave in timestamp order, only once they are old enough."""

import math

from usvd.estimation.feed import Reorder


def test_items_leave_oldest_first_and_ties_in_arrival_order():
    q = Reorder()
    for t, item in ((2.0, "imu2"), (1.9, "gps"), (2.0, "att2"), (1.0, "imu1")):
        q.push(t, item)
    assert q.pop_until(1.95) == [(1.0, "imu1"), (1.9, "gps")]
    assert len(q) == 2
    assert q.pop_until(1.99) == []
    assert [item for _, item in q.pop_until(5.0)] == ["imu2", "att2"]
    assert len(q) == 0


def test_a_stamp_that_is_not_a_number_leaves_at_once_and_blocks_nothing():
    q = Reorder()
    q.push(3.0, "later")
    q.push(math.nan, "nan")
    q.push(None, "none")
    assert [item for _, item in q.pop_until(0.0)] == ["nan", "none"]
    assert q.pop_until(3.0) == [(3.0, "later")]

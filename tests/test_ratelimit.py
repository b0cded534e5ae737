"""Per-sender token buckets: a burst, then the rate; senders apart; the table bounded."""

from __future__ import annotations

import pytest

from usvd.ratelimit import TokenBuckets


def test_a_sender_gets_its_burst_then_its_rate_and_others_are_apart():
    now = [0.0]
    b = TokenBuckets(rate_hz=10.0, burst=5, clock=lambda: now[0])
    assert [b.allow("v") for _ in range(7)] == [True] * 5 + [False] * 2
    assert b.allow("op")  # another sender has its own bucket
    now[0] = 0.25  # 2.5 tokens back
    assert [b.allow("v") for _ in range(3)] == [True, True, False]
    now[0] = 100.0  # never more than the burst
    assert sum(b.allow("v") for _ in range(10)) == 5


def test_the_table_forgets_the_longest_silent_sender():
    now = [0.0]
    b = TokenBuckets(rate_hz=1.0, burst=1, senders_max=2, clock=lambda: now[0])
    assert b.allow("a") and b.allow("b") and not b.allow("a")
    assert b.allow("c")  # a third sender: "b", silent the longest, is forgotten
    assert b.allow("b")  # so its bucket is full again
    with pytest.raises(ValueError):
        TokenBuckets(rate_hz=0, burst=1)

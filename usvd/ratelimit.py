"""Per-sender token buckets: how many requests each sender may make per second.

Thread-safe (Zenoh calls back on its own threads). A sender gets `burst` requests at once and
`rate_hz` a second after that; the table is bounded: past `senders_max` senders the ones not
heard from the longest are forgotten (a forgotten sender starts again with a full bucket).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable


class TokenBuckets:
    """`allow(sender)` -> True when `sender` may go on now (and takes one token)."""

    def __init__(
        self,
        rate_hz: float,
        burst: float,
        senders_max: int = 1024,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (rate_hz > 0 and burst >= 1 and senders_max >= 1):
            raise ValueError("rate_hz > 0, burst >= 1 and senders_max >= 1 are needed")
        self.rate_hz, self.burst, self.senders_max = rate_hz, burst, senders_max
        self.clock = clock
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()  # tokens, at
        self._lock = threading.Lock()

    def allow(self, sender: str) -> bool:
        now = self.clock()
        with self._lock:
            tokens, at = self._buckets.pop(sender, (self.burst, now))
            tokens = min(self.burst, tokens + (now - at) * self.rate_hz)
            ok = tokens >= 1.0
            self._buckets[sender] = (tokens - 1.0 if ok else tokens, now)
            while len(self._buckets) > self.senders_max:
                self._buckets.popitem(last=False)
            return ok

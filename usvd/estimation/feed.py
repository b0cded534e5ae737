"""The reorder window between the autopilot's messages and the pose filter.

The filter takes inputs in timestamp order, but they do not arrive in that order: ArduPilot
stamps a GPS fix with the time the fix reached it, and sends it in the same burst as IMU
samples stamped up to ~60 ms later. Inputs are therefore held for `REORDER_S` seconds of
autopilot time and released oldest first (ties in arrival order). The daemon and
`usvd bench replay` both feed the filter through this window, so the replay scores what the
daemon would publish.
"""

from __future__ import annotations

import heapq
import math
from typing import Generic, TypeVar

REORDER_S = 0.3  # inputs are held this long (autopilot time) and fed in order

T = TypeVar("T")


class Reorder(Generic[T]):
    """A time-ordered holding queue: `push(t, item)`, then `pop_until(horizon)`."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._seq = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, t: float, item: T) -> None:
        """Hold `item` stamped `t`; a stamp that is not a finite number goes out first (the
        filter refuses it with its reason) instead of blocking the queue."""
        key = t if isinstance(t, (int, float)) and math.isfinite(t) else -math.inf
        heapq.heappush(self._heap, (key, self._seq, item))
        self._seq += 1

    def pop_until(self, horizon: float) -> list[tuple[float, T]]:
        """Remove and return the items stamped at or before `horizon`, oldest first."""
        out = []
        heap = self._heap
        while heap and heap[0][0] <= horizon:
            t, _, item = heapq.heappop(heap)
            out.append((t, item))
        return out

"""The recent pose estimates, to know where the boat was at a past time (a reading's).

A reading arrives stamped with its own time (the echosounder's send time, a sonde line's
arrival), and the boat moves a metre or two a second: it is placed with the pose interpolated
at that time between the two estimates around it, and that pose's position covariance. A time
outside the history, or in a gap longer than `max_gap_s` (no estimate then: the filter not
anchored, or lost), has no pose: it is never extrapolated or bridged. The daemon adds an
estimate every tick, dead-reckoned ones included, and the mission clock stops while the link
is down, so a gap is an estimate missing; `max_gap_s` is a few ticks of mission time, more
than a loaded loop's (or a sped-up simulator's) tick, less than a boat turning round.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PastPose:
    """Where the boat was at `t` (mission clock): local metres, WGS84, position covariance."""

    t: float
    x: float
    y: float
    lat: float
    lon: float
    cov_xx: float
    cov_xy: float
    cov_yy: float


class PoseHistory:
    """Estimates in time order, the last `span_s` of them kept."""

    def __init__(self, span_s: float = 120.0, max_gap_s: float = 5.0) -> None:
        self.span_s, self.max_gap_s = span_s, max_gap_s
        self._poses: deque[PastPose] = deque()
        self._times: deque[float] = deque()

    def add(self, estimate) -> None:
        """One estimate (`usvd.estimation.Estimate`); a lost, unanchored or older one is
        not kept."""
        if estimate is None or estimate.health == "lost":
            return
        c = np.asarray(estimate.covariance)
        values = (estimate.t, estimate.x, estimate.y, estimate.lat, estimate.lon)
        pose = PastPose(*map(float, values), float(c[0, 0]), float(c[0, 1]), float(c[1, 1]))
        if not all(math.isfinite(v) for v in vars(pose).values()):
            return
        if self._times and pose.t <= self._times[-1]:
            return
        self._poses.append(pose)
        self._times.append(pose.t)
        while self._times[0] < pose.t - self.span_s:
            self._poses.popleft()
            self._times.popleft()

    @property
    def newest(self) -> float | None:
        """The time of the latest estimate kept (None: none yet)."""
        return self._times[-1] if self._times else None

    def at(self, t: float) -> PastPose | None:
        """The pose at `t`, linearly interpolated (covariance too) between the estimates
        around it; None outside the history or across a gap."""
        times = self._times
        if not times or not times[0] <= t <= times[-1]:
            return None
        i = bisect.bisect_left(times, t)
        if times[i] == t:
            return self._poses[i]
        a, b = self._poses[i - 1], self._poses[i]
        if b.t - a.t > self.max_gap_s:
            return None
        w = (t - a.t) / (b.t - a.t)
        mix = [(1 - w) * u + w * v for u, v in zip(vars(a).values(), vars(b).values(), strict=True)]
        return PastPose(t, *mix[1:])

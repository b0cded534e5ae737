"""Water readings as plain data, and the count of what was dropped and why.

Every instrument input (NMEA 0183 sentences, the autopilot's WATER_DEPTH) turns its input
into `Reading`s; whatever it cannot trust is counted in `Drops` by reason, never raised.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass

from usvd.instruments.config import Range

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Reading:
    """One measured value: what, how much, in what unit, from which instrument, and when.

    `time` is the mission-clock time the caller gave (the arrival, or the send time the
    message carries); georeferencing is the consumer's job.
    """

    quantity: str
    value: float
    unit: str
    instrument: str
    time: float


class Drops:
    """Inputs dropped, counted by reason; the first of each reason is logged once."""

    def __init__(self, instrument: str) -> None:
        self.instrument = instrument
        self.counts: Counter[str] = Counter()

    def drop(self, reason: str, detail: str = "", n: int = 1) -> None:
        if n and not self.counts[reason]:
            log.warning("%s: dropped (%s) %s", self.instrument, reason, detail[:120])
        self.counts[reason] += n

    def check(self, quantity: str, value: float, allowed: Range) -> bool:
        """Whether `value` is a finite value within `allowed`; if not, counted by reason."""
        if not math.isfinite(value):
            self.drop("not_finite", f"{quantity} = {value}")
            return False
        if quantity == "depth" and value < 0:
            self.drop("negative_depth", f"{value:g}")
            return False
        if value not in allowed:
            self.drop(
                "out_of_range", f"{quantity} = {value:g} not in [{allowed.min:g}, {allowed.max:g}]"
            )
            return False
        return True

    def as_dict(self) -> dict[str, int]:
        return dict(self.counts)


class InstrumentInput:
    """What every instrument input keeps for status: its name, readings made, drops by reason."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.drops = Drops(name)
        self.readings = 0  # readings produced

    def health(self) -> dict:
        """Plain data for status: the name, readings produced and drops by reason."""
        return {"name": self.name, "readings": self.readings, "dropped": self.drops.as_dict()}

"""The latest reading of each quantity from each instrument, and each instrument's status entry.

What `usv/<v>/water` publishes at 1 Hz (`values()`), and what `status.instruments` shows per
instrument (`status()`): its port, its counts, its latest values and whether it is stale (no
reading for `stale_s` of mission time, or none yet) or unhealthy (its port is not open).
"""

from __future__ import annotations

from collections.abc import Iterable

from usvd.instruments.readings import InstrumentInput, Reading


def _of(reading_instrument: str, name: str) -> bool:
    """Whether a reading's instrument is `name` or one of its sensors (`NAME.ID`)."""
    return reading_instrument == name or reading_instrument.startswith(name + ".")


class Latest:
    """Latest readings by (instrument, quantity); times are mission-clock seconds."""

    def __init__(self) -> None:
        self._latest: dict[tuple[str, str], Reading] = {}

    def add(self, readings: Iterable[Reading]) -> None:
        for r in readings:
            key = (r.instrument, r.quantity)
            old = self._latest.get(key)
            if old is None or r.time >= old.time:  # a late, older reading does not replace
                self._latest[key] = r

    def values(self, instrument: str | None = None) -> list[dict]:
        """Plain data, one per (instrument, quantity), in name order."""
        return [
            {
                "instrument": r.instrument,
                "quantity": r.quantity,
                "value": r.value,
                "unit": r.unit,
                "time": r.time,
            }
            for key, r in sorted(self._latest.items())
            if instrument is None or key[0] == instrument
        ]

    def last_time(self, instrument: str) -> float | None:
        """When `instrument` (or its sensors, `NAME.ID`) last gave a reading; None if never."""
        times = [r.time for (name, _), r in self._latest.items() if _of(name, instrument)]
        return max(times, default=None)

    def status(
        self, source: InstrumentInput, now: float, stale_s: float, port: dict | None = None
    ) -> dict:
        """`status.instruments` entry: counts, latest values, age, stale, port; unhealthy when
        the port is not open or the source says so (WATER_DEPTH's last `healthy` was 0)."""
        health = source.health()
        last = self.last_time(source.name)
        age = None if last is None else round(now - last, 3)
        return {
            **health,
            "latest": [v for v in self.values() if _of(v["instrument"], source.name)],
            "age_s": age,
            "stale": age is None or age > stale_s,
            "unhealthy": health.get("healthy") is False
            or (port is not None and not port["connected"]),
            "port": port,
        }

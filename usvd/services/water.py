"""The water instruments in the daemon: readings in, placed where and when they were measured,
stored in batches, latest values and status out.

- NMEA 0183 instruments (`[[instruments]]`): each read by its reader (`usvd.instruments.readers`:
  UDP on the loop, serial in a thread, neither blocking the loop), each line parsed on the loop
  and stamped on the mission clock at its arrival (DPT, MTW and XDR carry no time of their own);
- the autopilot's WATER_DEPTH (`[water_depth]`), from the daemon's MAVLink input path, stamped
  with its send time (time_boot_ms) mapped onto the mission clock by the autopilot's clock.

Every reading waits until the pose history (`usvd.estimation.history`, fed each tick) covers
its time, and is then placed with the pose interpolated there and its position covariance
(`PlacedReading`); one whose time the history does not cover (no estimate then) is kept
unplaced. The placed readings go to the water store (`usvd.water.store`) at most once a
second, each batch one transaction in an executor (an fsync), one batch at a time: a `kill -9`
loses at most the last second. A batch the store could not write is tried again with the next.
"""

from __future__ import annotations

import asyncio
import functools
import logging

from usvd.clocks import Clocks
from usvd.config import Config
from usvd.estimation.history import PoseHistory
from usvd.instruments.latest import Latest
from usvd.instruments.nmea import NmeaInstrument
from usvd.instruments.readers import open_reader
from usvd.instruments.readings import Reading
from usvd.instruments.water_depth import WaterDepth
from usvd.messages import CommandRejected
from usvd.water.placed import PlacedReading
from usvd.water.store import WaterStore, WaterStoreError

log = logging.getLogger(__name__)

FLUSH_S = 1.0  # store writes at most this often (monotonic s): what a kill -9 may lose
PLACE_WAIT_S = 2.0  # a reading no pose covers after this much mission time is kept unplaced
BACKLOG_MAX = 200_000  # readings held while the store cannot write; the oldest go beyond


class WaterService:
    """Owns the instrument readers and the WATER_DEPTH input; `tick` each loop turn."""

    def __init__(
        self,
        cfg: Config,
        clocks: Clocks,
        store: WaterStore,
        history: PoseHistory | None = None,
    ) -> None:
        """`clocks`: the autopilot link's (`AutopilotLink.clocks`), whose autopilot clock is
        the mission clock."""
        self.clocks, self.store = clocks, store
        self.history = history or PoseHistory()
        self.depth = WaterDepth(cfg.water_depth)
        self.nmea = [NmeaInstrument(c) for c in cfg.instruments]
        self.readers = [
            open_reader(i.config, functools.partial(self._line, i), i.drops) for i in self.nmea
        ]
        self.latest = Latest()
        self._pending: list[Reading] = []  # waiting for the pose history to cover them
        self._placed: list[PlacedReading] = []  # waiting for the next write
        self._writing: asyncio.Future | None = None
        self._next_flush = 0.0
        self.stored = 0  # readings written
        self.store_errors = 0  # batches the store refused or failed (tried again)
        self.lost = 0  # readings dropped from a backlog the store never took

    async def start(self) -> None:
        for reader in self.readers:
            await reader.start()

    # --- inputs (on the loop) -----------------------------------------------------------------
    def on_mavlink(self, msg) -> None:
        """WATER_DEPTH from the autopilot, at its send time on the mission clock."""
        if msg.get_type() == "WATER_DEPTH":
            t = self.clocks.of(msg).ms(msg.time_boot_ms)
            self._add(self.depth.message(msg, t))

    def _line(self, instrument: NmeaInstrument, line: bytes, arrival: float) -> None:
        """A reader's line, handed over on the loop as it arrives: timed by the mission clock
        now (the reader's `arrival` is its monotonic time, a moment before)."""
        self._add(instrument.line(line, self.clocks.autopilot.now()))

    def _add(self, readings: list[Reading]) -> None:
        if readings:
            self.latest.add(readings)
            self._pending.extend(readings)

    # --- placing and storing ------------------------------------------------------------------
    def tick(self, t: float, estimate, now: float) -> None:
        """One loop turn (monotonic `t`, mission clock `now`): the estimate into the history,
        due readings placed, a batch written when a second has passed."""
        self.history.add(estimate)
        self._place(now)
        if t >= self._next_flush and self._placed and self._writing is None:
            self._next_flush = t + FLUSH_S
            self._writing = asyncio.ensure_future(self._write())

    def _place(self, now: float, everything: bool = False) -> None:
        """Place the pending readings the history covers (or never will: too old); with
        `everything`, all of them (the last ones unplaced)."""
        newest = self.history.newest
        keep = []
        for r in self._pending:
            covered = newest is not None and r.time <= newest
            if covered or everything or r.time < now - PLACE_WAIT_S:
                self._placed.append(self._placed_reading(r))
            else:
                keep.append(r)
        self._pending = keep

    def _placed_reading(self, r: Reading) -> PlacedReading:
        p = self.history.at(r.time)
        where = (None,) * 7 if p is None else (p.x, p.y, p.lat, p.lon, p.cov_xx, p.cov_xy, p.cov_yy)
        return PlacedReading(r.time, r.quantity, r.value, r.unit, r.instrument, *where)

    async def _write(self) -> None:
        """The placed readings to the store, in an executor; kept for the next try on error."""
        batch, self._placed = self._placed, []
        try:
            await asyncio.get_running_loop().run_in_executor(None, self.store.append, batch)
            self.stored += len(batch)
        except Exception:  # noqa: BLE001 - a full disk must not stop the daemon
            self.store_errors += 1
            if self.store_errors == 1 or self.store_errors % 100 == 0:
                log.exception("water store: %d readings not written (tried again)", len(batch))
            self._placed = batch + self._placed
            over = len(self._placed) - BACKLOG_MAX
            if over > 0:
                self.lost += over
                del self._placed[:over]
        finally:
            self._writing = None

    async def flush(self) -> None:
        """Everything read so far placed (as far as the history allows) and written."""
        if self._writing is not None:
            await self._writing
        self._place(self.clocks.autopilot.now(), everything=True)
        if self._placed:
            self._writing = asyncio.ensure_future(self._write())
            await self._writing

    async def stats(self, since: float, until: float) -> dict[str, dict]:
        """Per quantity over `since..until` (mission clock; a sample's pump time): mean, min,
        max, n, unit, from the store once everything read so far is in it."""
        await self.flush()
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(None, self.store.stats, since, until)

    async def page(
        self,
        since: float | None,
        until: float | None,
        quantity: str | None,
        limit: int,
        after: int | None,
    ) -> dict:
        """`rpc/water`: one page of the stored readings (time order) and the next cursor."""
        loop = asyncio.get_running_loop()
        read = functools.partial(self.store.readings, since, until, quantity, limit, after)
        try:
            rows, cursor = await loop.run_in_executor(None, read)
        except WaterStoreError as e:
            raise CommandRejected(str(e)) from None
        return {"readings": [r.as_dict() for r in rows], "next": cursor}

    # --- what the shore sees ------------------------------------------------------------------
    def values(self) -> list[dict]:
        """`usv/<v>/water`: the latest reading of each quantity of each instrument."""
        return self.latest.values()

    def status(self, now: float) -> list[dict]:
        """`status.instruments`: each NMEA instrument, and the echosounder once it spoke."""
        out = [
            self.latest.status(i, now, i.config.stale_s, reader.health())
            for i, reader in zip(self.nmea, self.readers, strict=True)
        ]
        if self.depth.healthy is not None:
            out.append(self.latest.status(self.depth, now, self.depth.config.stale_s))
        return out

    async def close(self) -> None:
        """The readers closed, the last readings written, the store closed."""
        for reader in self.readers:
            await reader.close()
        try:
            await self.flush()
        finally:
            self.store.close()

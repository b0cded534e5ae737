"""The boat's consumables as the mission needs them: the bottle rack (kept in the store), the
battery as the autopilot reports it, and what the boat has learned it uses
(`usvd.mission.battery`), fed once a tick with the mission's activity and the pose."""

from __future__ import annotations

import logging
import math
import sqlite3

from usvd.autopilot import AutopilotLink
from usvd.config import MissionConfig
from usvd.messages import BatteryState, BottlesStatus
from usvd.mission.battery import (
    DRIVE,
    HOLD,
    BatteryLevel,
    Budget,
    Consumption,
    ConsumptionEstimator,
    FitCheck,
    Meter,
    budget,
    check_station,
)
from usvd.mission.state import MissionState as S
from usvd.mission.store import MissionStore, Rack
from usvd.storage import is_disk_full

log = logging.getLogger("usvd.resources")

ACTIVITY = {S.TRANSIT: DRIVE, S.RETURNING: DRIVE, S.STATION_KEEPING: HOLD, S.SAMPLING: HOLD}


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None


class Resources:
    """Bottles, battery and consumption; `observe` once a tick."""

    def __init__(self, cfg: MissionConfig, link: AutopilotLink, store: MissionStore) -> None:
        self.cfg, self.link, self.store = cfg, link, store
        self.estimator = ConsumptionEstimator(
            cfg.battery_prior_mah_per_m, cfg.battery_prior_mah_per_s
        )
        self.meter = Meter(self.estimator)
        self._leg: tuple[float, float] | None = None  # (planned m, metres driven at its start)
        try:
            store.fit_rack(cfg.bottles)
        except sqlite3.OperationalError as exc:  # the rack as stored until there is room
            if not is_disk_full(exc):
                raise
            log.error("mission.bottles = %d not stored (%s): the rack as before", cfg.bottles, exc)

    def leg_planned(self, length_m: float) -> None:
        """A route to a station or home was planned (not a re-plan of one): a new leg."""
        self._leg = (length_m, self.meter.driven_m)

    def observe(self, t: float, state: S, position: tuple[float, float] | None) -> None:
        """Feed the meter: what the mission is doing, where the boat is, the consumed count;
        a leg that arrived (STATION_KEEPING, HOME) to the estimator, one given up dropped."""
        self.meter.observe(t, ACTIVITY.get(state), position, self.battery().consumed_mah)
        leg = self._leg
        if leg is None or state in (S.PLANNING, S.TRANSIT, S.RETURNING):
            return
        if state in (S.STATION_KEEPING, S.HOME):
            self.estimator.add_leg(leg[0], self.meter.driven_m - leg[1])
        self._leg = None

    def rack(self) -> Rack:
        return self.store.rack()

    def battery(self) -> BatteryLevel:
        return self.link.battery()

    def consumption(self) -> Consumption:
        return self.estimator.estimate()

    def budget(self) -> Budget | None:
        """What the battery has left for stations (`usvd.mission.battery.Budget`), told to the
        fleet service with each lease; None: charge not known."""
        return budget(self.battery(), self.consumption(), self.cfg.battery_reserve_pct)

    def check(
        self, to_station_m: float, home_m: float, hold_s: float, distances: str
    ) -> FitCheck | None:
        """Does a station fit (`usvd.mission.battery.check_station`)? None: charge not known."""
        return check_station(
            self.battery(), self.consumption(), self.cfg.battery_reserve_pct,
            to_station_m, home_m, hold_s, distances,
        )  # fmt: skip

    def status(self) -> tuple[BottlesStatus | None, BatteryState]:
        """The rack (None without one) and the battery, for the status message."""
        rack = self.rack()
        bottles = None
        if rack.bottles:
            bottles = BottlesStatus(
                rack=rack.rack, bottles=rack.bottles, used=rack.used, left=rack.left,
                full=rack.full,
            )  # fmt: skip
        b, c = self.battery(), self.consumption()
        reserve = b.reserve_mah(self.cfg.battery_reserve_pct)
        return bottles, BatteryState(
            remaining_pct=b.remaining_pct, voltage_v=b.voltage_v, current_a=b.current_a,
            consumed_mah=b.consumed_mah, capacity_mah=b.capacity_mah, left_mah=b.left_mah,
            reserve_mah=reserve, mah_per_m=_finite(c.per_m_mah), mah_per_s=_finite(c.per_s_mah),
            consumption=c.source, learned_m=c.metres, learned_s=c.seconds,
            route_factor=c.route_factor,
        )  # fmt: skip

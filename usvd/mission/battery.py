"""What the battery has left, what the boat uses, and whether a station still fits: plain data.

The boat learns its own consumption: charge per metre driven (transit, going home) and per
second of holding (station keeping, pumping), from the autopilot's consumed-charge count
(BATTERY_STATUS.current_consumed) against the metres and seconds of each activity between two
changes of that count (`Meter`). Until it has seen `LEARN_M` metres / `LEARN_S` seconds of one
activity it uses the configuration's prior for it (conservative: a boat that guesses low comes
home late). Recent use weighs more (half-lives `HALF_LIFE_M`, `HALF_LIFE_S`): wind and current
change what a metre costs.

The metres a station costs are the planner's (the route there and home), and a boat drives more
than it plans (the follower's line, turning round, detours round what the sensor found): the
estimator also learns the ratio of metres driven to metres planned over whole legs (`add_leg`),
1 until it has seen LEARN_M planned metres, and the check scales the routes by it.

Before each station `check_station` asks: do the way there, its hold and pump time and the way
home from there fit in what is left minus the reserve? The mission goes home when they do not.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

LEARN_M = 50.0  # metres driven before the learned charge per metre is used
LEARN_S = 20.0  # seconds held before the learned charge per second is used
MIN_LEG_M = 10.0  # shorter legs say little of the driven / planned ratio
# what a station is predicted to cost is raised by this: the learned averages miss what comes
# in short bursts (turning round at a station, braking, settling at home: in the simulator a
# way home planned at 53 m cost 321 mAh against 232 predicted from the averages)
NEED_MARGIN = 1.25
HALF_LIFE_M = 2000.0  # driving this far halves the weight of what was learned before
HALF_LIFE_S = 1200.0
DRIVE, HOLD = "drive", "hold"


@dataclass(frozen=True)
class BatteryLevel:
    """The battery as the autopilot reports it; None where it does not say."""

    remaining_pct: float | None = None
    consumed_mah: float | None = None
    capacity_mah: float | None = None
    current_a: float | None = None
    voltage_v: float | None = None

    @property
    def left_mah(self) -> float | None:
        """Charge left: capacity minus consumed (Rover's own count), else capacity x %."""
        cap = self.capacity_mah
        if not cap:
            return None
        if self.consumed_mah is not None:
            return max(0.0, cap - self.consumed_mah)
        if self.remaining_pct is not None:
            return cap * self.remaining_pct / 100.0
        return None

    def reserve_mah(self, reserve_pct: float) -> float | None:
        """`reserve_pct` of the capacity (None when the capacity is not known)."""
        return self.capacity_mah * reserve_pct / 100.0 if self.capacity_mah else None


@dataclass(frozen=True)
class Consumption:
    """Charge per metre driven and per second held; whether each is learned or the prior."""

    per_m_mah: float
    per_s_mah: float
    learned_m: bool
    learned_s: bool
    metres: float  # weighted evidence behind the learned figures
    seconds: float
    route_factor: float = 1.0  # metres driven per metre planned (learned; 1 until then)

    @property
    def source(self) -> str:
        if self.learned_m and self.learned_s:
            return "learned"
        if self.learned_m or self.learned_s:
            return (
                "learned per "
                + ("metre" if self.learned_m else "second")
                + ", prior per "
                + ("second" if self.learned_m else "metre")
            )
        return "prior (not learned yet)"


class ConsumptionEstimator:
    """Learns charge per metre driven and per second held from pieces of the boat's own use."""

    def __init__(self, prior_per_m_mah: float, prior_per_s_mah: float) -> None:
        for name, v in (("per metre", prior_per_m_mah), ("per second", prior_per_s_mah)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"the prior {name} must be a positive number, got {v!r}")
        self.prior_per_m, self.prior_per_s = prior_per_m_mah, prior_per_s_mah
        self._drive = [0.0, 0.0]  # (mAh, metres), exponentially weighted
        self._hold = [0.0, 0.0]  # (mAh, seconds)
        self._legs = [0.0, 0.0]  # (metres driven, metres planned)

    def add(self, activity: str, mah: float, amount: float) -> None:
        """`mah` used over `amount` metres (DRIVE) or seconds (HOLD); bad pieces are dropped."""
        if not (math.isfinite(mah) and math.isfinite(amount)) or mah < 0 or amount <= 0:
            return
        sums, half = (self._drive, HALF_LIFE_M) if activity == DRIVE else (self._hold, HALF_LIFE_S)
        keep = 0.5 ** (amount / half)
        sums[0] = sums[0] * keep + mah
        sums[1] = sums[1] * keep + amount

    def add_leg(self, planned_m: float, driven_m: float) -> None:
        """A leg driven to its end: `driven_m` metres for a route planned `planned_m` long."""
        if not (math.isfinite(planned_m) and math.isfinite(driven_m)) or planned_m < MIN_LEG_M:
            return
        keep = 0.5 ** (planned_m / HALF_LIFE_M)
        self._legs[0] = self._legs[0] * keep + max(driven_m, 0.0)
        self._legs[1] = self._legs[1] * keep + planned_m

    def estimate(self) -> Consumption:
        (dm, m), (hm, s), (driven, planned) = self._drive, self._hold, self._legs
        factor = max(1.0, driven / planned) if planned >= LEARN_M else 1.0
        learned_m, learned_s = m >= LEARN_M, s >= LEARN_S
        return Consumption(
            per_m_mah=dm / m if learned_m else self.prior_per_m,
            per_s_mah=hm / s if learned_s else self.prior_per_s,
            learned_m=learned_m,
            learned_s=learned_s,
            metres=m,
            seconds=s,
            route_factor=factor,
        )


class Meter:
    """Cuts the boat's use into pieces of one activity between two changes of the consumed
    count (a whole number of mAh each) and hands them to the estimator; a piece during which
    the activity changed, the position was lost or the count went backwards is dropped."""

    def __init__(self, estimator: ConsumptionEstimator) -> None:
        self.estimator = estimator
        self._piece: tuple[str | None, float, float] | None = None  # activity, t0, mAh0
        self._metres = 0.0
        self._xy: tuple[float, float] | None = None
        self.driven_m = 0.0  # all metres driven (DRIVE with a position), for the legs
        self._odo: tuple[float, float] | None = None

    def observe(
        self, t: float, activity: str | None, xy: tuple[float, float] | None, consumed: float | None
    ) -> None:
        """One tick: mission time `t`, DRIVE / HOLD / None, the position, the consumed mAh."""
        odo = xy if activity == DRIVE else None
        if odo is not None and self._odo is not None:
            self.driven_m += math.dist(odo, self._odo)
        self._odo = odo
        piece = self._piece
        if consumed is None or piece is None or piece[0] != activity or t < piece[1]:
            self._start(t, activity, xy, consumed)
            return
        if activity == DRIVE:
            if xy is None:
                self._start(t, activity, xy, consumed)
                return
            if self._xy is not None:
                self._metres += math.hypot(xy[0] - self._xy[0], xy[1] - self._xy[1])
            self._xy = xy
        used = consumed - piece[2]
        if used == 0:
            return
        if used > 0 and activity is not None:
            amount = self._metres if activity == DRIVE else t - piece[1]
            self.estimator.add(activity, used, amount)
        self._start(t, activity, xy, consumed)

    def _start(self, t: float, activity: str | None, xy, consumed: float | None) -> None:
        self._piece = None if consumed is None else (activity, t, consumed)
        self._metres, self._xy = 0.0, xy


@dataclass(frozen=True)
class Budget:
    """What the battery has left for stations and what they cost, margins in: `usable_mah`
    (charge left minus the reserve), mAh per metre planned (the charge per metre x the metres
    driven per metre planned x NEED_MARGIN) and per second on station (x NEED_MARGIN). The one
    rule the boat (`check_station`, before each station) and the fleet's allocation
    (`usvd.fleet.allocate`, over a whole route) both keep: what is still to drive, home
    included, and to hold fits when its `need` <= `usable_mah`."""

    usable_mah: float
    per_m_mah: float
    per_s_mah: float
    capacity_mah: float

    def need(self, metres: float, seconds: float) -> float:
        return self.per_m_mah * metres + self.per_s_mah * seconds

    def figures(self) -> dict[str, float]:
        return asdict(self)


def budget(level: BatteryLevel, consumption: Consumption, reserve_pct: float) -> Budget | None:
    """The `Budget` of a battery at `level` used at `consumption`, keeping `reserve_pct` of its
    capacity; None when the charge is not known."""
    left, reserve = level.left_mah, level.reserve_mah(reserve_pct)
    if left is None or reserve is None:
        return None
    c = consumption
    return Budget(left - reserve, NEED_MARGIN * c.per_m_mah * c.route_factor,
                  NEED_MARGIN * c.per_s_mah, float(level.capacity_mah))  # fmt: skip


@dataclass(frozen=True)
class FitCheck:
    """Whether a station and the way home fit in the battery, with the figures."""

    fits: bool
    need_mah: float
    left_mah: float
    reserve_mah: float
    to_station_m: float
    home_m: float
    hold_s: float
    per_m_mah: float
    per_s_mah: float
    route_factor: float
    consumption: str  # learned / prior ...
    distances: str  # how the metres were found

    def figures(self) -> dict[str, float | str | bool]:
        return asdict(self)

    def text(self) -> str:
        verdict = "fits" if self.fits else "does not fit"
        return (
            f"{self.to_station_m:.0f} m there, {self.hold_s:.0f} s on station, {self.home_m:.0f} m "
            f"home: {self.need_mah:.0f} mAh {verdict} in {self.left_mah:.0f} mAh left minus "
            f"{self.reserve_mah:.0f} mAh reserve ({self.per_m_mah:.2f} mAh/m x "
            f"{self.route_factor:.2f} driven per planned, {self.per_s_mah:.2f} mAh/s, "
            f"x {NEED_MARGIN:g} margin, {self.consumption}; distances {self.distances})"
        )


def check_station(
    level: BatteryLevel,
    consumption: Consumption,
    reserve_pct: float,
    to_station_m: float,
    home_m: float,
    hold_s: float,
    distances: str,
) -> FitCheck | None:
    """Do the way to a station, `hold_s` there and the way home fit in the `budget` (what is
    left minus `reserve_pct` of the capacity, x NEED_MARGIN)? None when the charge is not
    known."""
    b = budget(level, consumption, reserve_pct)
    if b is None:
        return None
    c = consumption
    need = b.need(to_station_m + home_m, hold_s)
    return FitCheck(
        fits=need <= b.usable_mah,
        need_mah=need,
        left_mah=level.left_mah,
        reserve_mah=level.reserve_mah(reserve_pct),
        to_station_m=to_station_m,
        home_m=home_m,
        hold_s=hold_s,
        per_m_mah=c.per_m_mah,
        per_s_mah=c.per_s_mah,
        route_factor=c.route_factor,
        consumption=c.source,
        distances=distances,
    )

"""What a fleet map shows (`usv/<fleet>/status`): each boat's stations in visiting order, the
campaigns' progress, each boat's time left and the fleet's ETA. Plain data: no Zenoh, no SQLite.

A boat's time left is an estimate: from its position now (its last lease answer) to its next
station in a straight line, then station to station over water where the last allocation
measured it (the boat's own planner, `rpc/distances`) and in a straight line where it did not
(a pair it was not measured with, or after a restart of the service), at the cruise speed,
plus each station's hold and pump time; a station it is on counts in full. The fleet's ETA is
the largest of the boats' times left.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from usvd.fleet.store import FleetStation
from usvd.geo import LocalFrame
from usvd.messages import (
    FleetBoatState,
    FleetCampaignState,
    FleetEvent,
    FleetStationState,
    FleetStatusMsg,
)


@dataclass(frozen=True)
class Legs:
    """Metres over water as a boat's planner gave them for an allocation: `matrix[i, j]`
    between the stations `index` numbers (row 0 was the boat; inf: no way)."""

    index: dict[str, int]
    matrix: np.ndarray


def visiting_order(stations: Sequence[FleetStation]) -> dict[str, list[FleetStation]]:
    """Each boat's assigned stations in the order it goes: the one it took, then the ones
    granted to it, then by rank (the allocation's order)."""
    out: dict[str, list[FleetStation]] = {}
    for st in stations:
        if st.status == "assigned" and st.boat is not None:
            out.setdefault(st.boat, []).append(st)
    for route in out.values():
        route.sort(key=lambda s: (not s.started, not s.granted, s.rank, s.seq))
    return out


def remaining_s(position: Sequence[float] | None, route: Sequence[FleetStation],
                legs: Legs | None, speed_m_s: float,
                service_s: Callable[[FleetStation], float]) -> float:  # fmt: skip
    """Seconds for a boat at `position` ([lat, lon], None: not known, the first leg left out)
    to do `route` in order (see the module docstring)."""
    if not route:
        return 0.0
    lat = np.array([s.lat for s in route])
    lon = np.array([s.lon for s in route])
    frame = LocalFrame(float(lat[0]), float(lon[0]))
    x, y = (np.atleast_1d(a) for a in frame.to_enu(lat, lon))
    metres = np.hypot(np.diff(x), np.diff(y))
    if legs is not None and len(route) > 1:
        idx = np.array([legs.index.get(s.station_id, -1) for s in route])
        a, b = idx[:-1], idx[1:]
        known = (a >= 0) & (b >= 0)
        water = np.full(len(metres), np.inf)
        water[known] = legs.matrix[a[known], b[known]]
        metres = np.where(np.isfinite(water), water, metres)
    first = 0.0
    if position is not None:
        px, py = frame.to_enu(float(position[0]), float(position[1]))
        first = float(np.hypot(px - x[0], py - y[0]))
    drive = (first + float(metres.sum())) / speed_m_s
    return drive + sum(service_s(s) for s in route)


def fleet_status(
    fleet: str,
    campaigns: Sequence[dict[str, Any]],
    stations: Sequence[FleetStation],
    boats: dict[str, dict[str, Any]],
    legs: dict[str, Legs],
    speed_m_s: float,
    service_s: Callable[[FleetStation], float],
    events: Sequence[dict[str, Any]],
) -> FleetStatusMsg:
    """The fleet's status message. `campaigns`, `stations`, `events`: the store's; `boats`:
    name -> its `alive`, `unfit`, `state` and `position` ([lat, lon] or None)."""
    routes = visiting_order(stations)
    order = {s.station_id: i + 1 for route in routes.values() for i, s in enumerate(route)}
    rows = [
        FleetStationState(
            station_id=s.station_id, campaign=s.campaign, lat=s.lat, lon=s.lon, status=s.status,
            boat=s.boat, order=order.get(s.station_id), epoch=s.epoch, started=s.started,
            in_doubt=s.in_doubt, note=s.note,
        )
        for s in stations
    ]  # fmt: skip
    by_boat = {}
    for name in sorted({*boats, *routes}):
        b = boats.get(name) or {"alive": False}
        route = routes.get(name, [])
        left = remaining_s(b.get("position"), route, legs.get(name), speed_m_s, service_s)
        by_boat[name] = FleetBoatState(
            alive=bool(b.get("alive")), unfit=b.get("unfit"), state=b.get("state"),
            position=b.get("position"), remaining=len(route), remaining_s=round(left, 1),
        )  # fmt: skip
    counts = Counter((s.campaign, s.status) for s in stations)
    progress = [
        FleetCampaignState(
            name=c["name"], status=c["status"],
            stations=sum(n for (name, _), n in counts.items() if name == c["name"]),
            done=counts[c["name"], "done"], failed=counts[c["name"], "failed"],
            cancelled=counts[c["name"], "cancelled"],
        )
        for c in campaigns
    ]  # fmt: skip
    eta = max((b.remaining_s for b in by_boat.values() if b.remaining), default=None)
    return FleetStatusMsg(
        fleet=fleet,
        campaigns=progress,
        boats=by_boat,
        stations=rows,
        eta_s=eta,
        events=[FleetEvent(**{k: e[k] for k in FleetEvent.model_fields}) for e in events],
    )

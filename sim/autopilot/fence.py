"""The simulated Rover's geofence: kept and served as ArduPilot does, and its breach action.

- Storage and the mission protocol with mission_type FENCE (GCS_MAVLink's MissionItemProtocol,
  `MissionItemProtocol_Fence`): download (MISSION_REQUEST_LIST -> MISSION_COUNT, then
  MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ITEM_INT), upload (MISSION_COUNT -> the
  vehicle asks MISSION_REQUEST_INT for each item, re-asking after a second of silence and
  giving up after UPLOAD_TIMEOUT_S with "Fence upload timeout"; MISSION_ACK when it is written),
  MISSION_CLEAR_ALL. Other mission types get an empty list (no mission, no rally points).
- The breach check (Rover::fence_check, 10 Hz): with FENCE_ENABLE 1 and armed, a new breach
  says "Fence Breached" and FENCE_ACTION switches the mode (1 RTL, 2 HOLD; RTL falls back to
  HOLD, as Rover's fall-through does; 0 report only).
- The distance from the boat to the fence's edge along a ray (what Rover SITL's proximity
  backend measures, `sim.autopilot.proximity`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from shapely.geometry import LineString, Point, box
from shapely.prepared import prep

from sim.autopilot.links import Link
from sim.autopilot.modes import HOLD, RTL
from usvd.fence import Fence, FenceError, FenceItem

if TYPE_CHECKING:
    from sim.autopilot.vehicle import SimAutopilot

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
REREQUEST_S = 1.0  # an upload's next MISSION_REQUEST_INT again after this silence
UPLOAD_TIMEOUT_S = 8.0
CHECK_S = 0.1  # Rover checks the fence at 10 Hz
EXTENT_M = 5000.0  # the world the fence's outside is measured in, around the datum


class SimFence:
    """The stored fence, the upload in progress, and the breach state of `vehicle`."""

    def __init__(self, vehicle: SimAutopilot, fence: Fence | None = None) -> None:
        self.ap = vehicle
        self.items: list[FenceItem] = []
        self.allowed = None  # shapely geometry (local metres) or None: no fence
        self._prepared = None
        self._upload: dict | None = None  # link, count, items, last request time
        self._next_check = 0.0
        self.breached = False
        self.breach_count = 0
        self.handlers = {
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request_item,
            "MISSION_REQUEST": self._on_request_item,
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_CLEAR_ALL": self._on_clear_all,
        }
        if fence is not None:
            self.write(fence.items())

    # --- storage ----------------------------------------------------------------------------
    def write(self, items: list[FenceItem]) -> None:
        """Store `items` (AC_PolyFence_loader::write_fence): FenceError if they are no fence."""
        fence = Fence.from_items(items)
        self.items = list(items)
        if fence.zones:
            self.allowed = fence.allowed(
                self.ap.frame, box(-EXTENT_M, -EXTENT_M, EXTENT_M, EXTENT_M)
            )
            self._prepared = prep(self.allowed)
        else:
            self.allowed = self._prepared = None

    def inside(self, x: float, y: float) -> bool:
        """(x, y) local metres lies inside the fence (True without one)."""
        return self._prepared is None or self._prepared.contains(Point(x, y))

    def distance(self, x: float, y: float, bearing: float, max_m: float) -> float:
        """Metres along compass `bearing` from (x, y) to the fence's edge (inf: none within
        `max_m`)."""
        if self.allowed is None:
            return math.inf
        ray = LineString([(x, y), (x + max_m * math.sin(bearing), y + max_m * math.cos(bearing))])
        cut = ray.intersection(self.allowed.boundary)
        if cut.is_empty:
            return math.inf
        return Point(x, y).distance(cut)

    # --- the breach check ---------------------------------------------------------------------
    def check(self) -> None:
        """Rover::fence_check, at most CHECK_S apart: a new breach and its action."""
        ap = self.ap
        if ap.t < self._next_check:
            return
        self._next_check = ap.t + CHECK_S
        inside = self.inside(*ap.position()) if ap.ekf_ready else True
        if inside or not ap.params["FENCE_ENABLE"]:
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        self.breach_count += 1
        ap.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Fence Breached")
        action = ap.params["FENCE_ACTION"]
        if not ap.armed or action == 0:
            return
        if action == 1 and ap.set_mode(RTL):
            return
        ap.set_mode(HOLD)

    def fence_status(self):
        """FENCE_STATUS (Rover sends it with EXTENDED_STATUS while the fence is enabled)."""
        ap = self.ap
        if not ap.params["FENCE_ENABLE"]:
            return None
        return mavlink.MAVLink_fence_status_message(
            int(self.breached), self.breach_count, 4 if self.breached else 0, ap.time_boot_ms
        )

    # --- the mission protocol -----------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        return msg.target_system in (0, self.ap.sysid) and msg.target_component in (
            0,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
        )

    def _ack(self, link: Link, msg, result: int) -> None:
        link.send(
            link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, FENCE)
        )

    def _on_request_list(self, link: Link, msg) -> None:
        if not self._for_us(msg):
            return
        count = len(self.items) if msg.mission_type == FENCE else 0
        link.send(
            link.mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), count, msg.mission_type
            )
        )

    def _on_request_item(self, link: Link, msg) -> None:
        if not self._for_us(msg) or msg.mission_type != FENCE:
            return
        if not 0 <= msg.seq < len(self.items):
            self._ack(link, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = self.items[msg.seq]
        link.send(
            link.mav.mission_item_int_encode(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                msg.seq,
                mavlink.MAV_FRAME_GLOBAL,
                it.command,
                0,
                0,
                it.param1,
                0.0,
                0.0,
                0.0,
                int(round(it.lat * 1e7)),
                int(round(it.lon * 1e7)),
                0.0,
                FENCE,
            )
        )

    def _on_count(self, link: Link, msg) -> None:
        if not self._for_us(msg) or msg.mission_type != FENCE:
            return
        if msg.count == 0:
            self.write([])
            self._ack(link, msg, mavlink.MAV_MISSION_ACCEPTED)
            return
        self._upload = {
            "link": link,
            "src": (msg.get_srcSystem(), msg.get_srcComponent()),
            "count": msg.count,
            "items": [],
            "asked": self.ap.t,
            "heard": self.ap.t,
        }
        self._request_next()

    def _request_next(self) -> None:
        up = self._upload
        link = up["link"]
        up["asked"] = self.ap.t
        link.send(link.mav.mission_request_int_encode(*up["src"], len(up["items"]), FENCE))

    def _on_item(self, link: Link, msg) -> None:
        up = self._upload
        if up is None or not self._for_us(msg) or msg.mission_type != FENCE:
            return
        if msg.seq != len(up["items"]):  # a repeat or out of order: ask for the one we want
            self._request_next()
            return
        if msg.frame not in (0, 3, 5, 6, 10, 11):  # MAV_FRAME_GLOBAL*
            self._upload = None
            self._ack(link, msg, mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        up["heard"] = self.ap.t
        up["items"].append(FenceItem(msg.command, msg.x * 1e-7, msg.y * 1e-7, msg.param1))
        if len(up["items"]) < up["count"]:
            self._request_next()
            return
        self._upload = None
        try:
            self.write(up["items"])
        except FenceError as exc:
            self.ap.statustext(mavlink.MAV_SEVERITY_WARNING, f"Fence: {exc}"[:50])
            self._ack(link, msg, mavlink.MAV_MISSION_ERROR)
            return
        self._ack(link, msg, mavlink.MAV_MISSION_ACCEPTED)

    def _on_clear_all(self, link: Link, msg) -> None:
        if not self._for_us(msg) or msg.mission_type != FENCE:
            return
        self.write([])
        self._ack(link, msg, mavlink.MAV_MISSION_ACCEPTED)

    def update_upload(self) -> None:
        """Re-ask a silent uploader for its next item; give up after UPLOAD_TIMEOUT_S."""
        up = self._upload
        if up is None:
            return
        t = self.ap.t
        if t - up["heard"] > UPLOAD_TIMEOUT_S:
            self._upload = None
            self.ap.statustext(mavlink.MAV_SEVERITY_WARNING, "Fence upload timeout")
        elif t - up["asked"] >= REREQUEST_S:
            self._request_next()

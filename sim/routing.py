"""MAVLink routing between an autopilot's links, as ArduPilot's MAVLink_routing does it.

Read in ArduPilot's libraries/GCS_MAVLink/MAVLink_routing.cpp (`check_and_forward`):

- every message teaches a route: its (sysid, compid) is reachable over the channel it came on;
- a message with no target, or target system 0, is forwarded to every other channel on which
  some route is known, and handled locally too;
- a message for another system goes to the channels where that system was seen; one for
  another component of our own system to the channels where that component was seen (and is
  handled locally only when it could not be forwarded);
- HEARTBEAT goes to every other active channel (one on which MAVLink has been received,
  GCS_MAVLINK's `mavlink_active`), except those where its sender was seen;
- RADIO / RADIO_STATUS and ADSB_VEHICLE are never forwarded, nor our own messages looped back.

Forwarding resends the packet's own bytes (source ids, sequence number, signature unchanged).
A channel is anything with `connected()` and `send_bytes(data)`: a socket link or a component
inside the simulator (the scanner on its "serial port").
"""

from __future__ import annotations

from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

NOT_FORWARDED = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_RADIO,
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
    }
)


class Channel(Protocol):
    def connected(self) -> bool: ...

    def send_bytes(self, data: bytes, droppable: bool = False) -> None: ...


class Router:
    """The routing table of one autopilot (`sysid`, `compid`) and its forwarding rules."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid, self.compid = sysid, compid
        self.routes: list[tuple[int, int, Channel]] = []  # (sysid, compid, channel)
        self.active: list[Channel] = []  # channels MAVLink has been received on

    def learn(self, channel: Channel, msg) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src[0] == 0 or src == (self.sysid, self.compid):
            return
        if not any(r[:2] == src and r[2] is channel for r in self.routes):
            self.routes.append((*src, channel))

    def heard_beyond(self, channel: Channel) -> bool:
        """A broadcast from `channel` would reach another channel (a route is known there)."""
        return any(out is not channel for _, _, out in self.routes)

    def check_and_forward(self, channel: Channel, msg) -> bool:
        """Learn from and forward `msg`, which came on `channel`; True to handle it locally."""
        msg_id = msg.get_msgId()
        radio = msg_id in (mavlink.MAVLINK_MSG_ID_RADIO, mavlink.MAVLINK_MSG_ID_RADIO_STATUS)
        if not radio and all(channel is not c for c in self.active):
            self.active.append(channel)
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (self.sysid, self.compid):
            return True  # our own messages looped back
        self.learn(channel, msg)
        if msg_id in NOT_FORWARDED:
            return True
        data = bytes(msg.get_msgbuf())
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._forward_heartbeat(channel, msg, data)
            return True
        target_system = getattr(msg, "target_system", -1)
        target_component = getattr(msg, "target_component", -1)
        broadcast_system = target_system in (0, -1)
        broadcast_component = target_component in (0, -1)
        match_system = broadcast_system or target_system == self.sysid
        match_component = match_system and (broadcast_component or target_component == self.compid)
        local = match_system and match_component
        if local and not broadcast_system and not broadcast_component:
            return True  # for us alone
        sent: list[Channel] = []
        for sysid, compid, out in self.routes:
            wanted = broadcast_system or (
                target_system == sysid
                and (broadcast_component or target_component == compid or not match_system)
            )
            if wanted and out is not channel and all(out is not s for s in sent):
                out.send_bytes(data, droppable=True)
                sent.append(out)
        return local or (not sent and match_system)

    def _forward_heartbeat(self, channel: Channel, msg, data: bytes) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        sources = [r[2] for r in self.routes if r[:2] == src]
        for out in self.active:
            if out is channel or not out.connected() or any(out is s for s in sources):
                continue
            out.send_bytes(data)

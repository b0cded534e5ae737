"""The pump counts as on only when the autopilot says so: its COMMAND_ACK, then its RELAY_STATUS.

Against the simulated Rover in this process (real MAVLink over loopback TCP), and on encoded
RELAY_STATUS messages fed to the pump directly for what the simulator cannot show (an
autopilot that streams no RELAY_STATUS).
"""

from __future__ import annotations

import asyncio

import pytest

from usvd.autopilot import AutopilotLink, mavlink
from usvd.pump import NO_STATUS_AFTER_S, STREAM_STALE_S, Pump, PumpFailed


def with_pump(url: str, relay: int, scenario):
    """Run `scenario(pump, link)` with a connected link and a first RELAY_STATUS in."""

    async def main():
        link = AutopilotLink(url)
        pump = Pump(link, relay)
        await link.start()
        try:
            await link.wait_connected(10)
            for _ in range(100):
                if pump.latest is not None:
                    break
                await asyncio.sleep(0.05)
            return await scenario(pump, link)
        finally:
            await link.close()

    return asyncio.run(main())


def test_an_existing_relay_is_confirmed_by_ack_and_relay_status(sim):
    s, url = sim

    async def scenario(pump, link):
        fine, text = pump.check(connected=True)
        assert fine and "pump relay 0 is present" in text and "relays: 0" in text
        assert pump.check(connected=True) is None  # said once
        assert await pump.switch(True) == "ack+relay_status"
        assert pump.is_on and s.pump_on
        assert pump.status().model_dump() == {
            "relay": 0, "present": True, "on": True, "relay_status": True
        }  # fmt: skip
        assert await pump.switch(False) == "ack+relay_status"
        assert not pump.is_on and not s.pump_on

    with_pump(url, 0, scenario)


def test_a_missing_relay_is_reported_and_refused_with_the_autopilots_answer(sim):
    s, url = sim

    async def scenario(pump, link):
        fine, text = pump.check(connected=True)
        assert not fine and "pump relay 5 is not present" in text
        assert "RELAY6_FUNCTION" in text and "relays: 0" in text
        with pytest.raises(PumpFailed, match="MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED") as e:
            await pump.switch(True)
        assert e.value.relay == 5 and e.value.on
        assert pump.status().present is False and not s.pump_on

    with_pump(url, 5, scenario)


def test_an_accepted_start_that_relay_status_does_not_show_is_not_confirmed(sim):
    s, url = sim
    s.relays.set = lambda instance, setting: True  # the autopilot ACKs, the output stays off

    async def scenario(pump, link):
        pump.confirm_timeout_s = 0.5
        with pytest.raises(PumpFailed, match="accepted, but RELAY_STATUS shows it off"):
            await pump.switch(True)

    with_pump(url, 0, scenario)


def relay_status(present: int, on: int):
    tx, rx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    [msg] = rx.parse_buffer(tx.relay_status_encode(1000, on, present).pack(tx))
    return msg


def test_without_relay_status_the_relay_cannot_be_checked_and_that_is_said_once():
    now = [100.0]
    link = AutopilotLink("tcp:127.0.0.1:1")
    link.clocks.set_autopilot(1, 1)  # as its first HEARTBEAT would
    pump = Pump(link, 2, clock=lambda: now[0])
    assert pump.check(connected=False) is None
    assert pump.check(connected=True) is None  # the link just came up
    now[0] += NO_STATUS_AFTER_S
    fine, text = pump.check(connected=True)
    assert fine and "sends no RELAY_STATUS" in text and "COMMAND_ACK only" in text
    assert pump.check(connected=True) is None
    assert pump.status().model_dump() == {
        "relay": 2, "present": None, "on": None, "relay_status": False
    }  # fmt: skip
    # then RELAY_STATUS does come: what it shows is said, and again when it changes
    pump._on_message(relay_status(present=0b101, on=0b100))
    fine, text = pump.check(connected=True)
    assert fine and "pump relay 2 is present" in text and "relays: 0, 2" in text
    assert pump.status().on and pump.status().relay_status
    pump._on_message(relay_status(present=0b001, on=0))
    fine, text = pump.check(connected=True)
    assert not fine and "not present" in text and "RELAY3_FUNCTION = 1" in text
    assert pump.check(connected=True) is None
    now[0] += STREAM_STALE_S + 0.1  # no RELAY_STATUS since: a start is confirmed by its ACK
    assert not pump.streams and pump.status().relay_status is False

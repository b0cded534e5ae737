"""UTC with its source and the mission clock, for every record and message (`usvd.timebase`)."""

from __future__ import annotations

from usvd import timebase
from usvd.messages import EventMsg
from usvd.timebase import TimeBase


def test_the_system_clock_is_flagged_until_the_kernel_says_it_is_synchronised():
    wall, mono, synced = [1_000.0], [50.0], [False]
    tb = TimeBase(lambda: None, lambda: wall[0], lambda: mono[0], lambda: synced[0])
    assert (tb.now().utc, tb.now().utc_source, tb.now().mission_s) == (
        1_000.0,
        "system_unsynced",
        None,
    )
    synced[0] = True
    mono[0] += 1.0  # the kernel is asked at most once a second
    assert tb.now().utc_source == "system"


def test_a_jump_of_the_system_clock_against_the_monotonic_clock_is_seen_once():
    wall, mono = [1_000.0], [50.0]
    tb = TimeBase(lambda: None, lambda: wall[0], lambda: mono[0], lambda: True)
    wall[0] += 10.0
    mono[0] += 10.0
    assert tb.check_jump() is None  # both moved on together
    wall[0] -= 2 * 365 * 86400.0
    assert tb.check_jump() == -2 * 365 * 86400.0
    assert tb.check_jump() is None
    wall[0] += 1.5  # less than JUMP_S: drift, not a jump
    assert tb.check_jump() is None


def test_messages_carry_the_utc_its_source_and_the_mission_clock(monkeypatch):
    tb = TimeBase(lambda: 42.5, lambda: 1_000.0, lambda: 0.0, lambda: False)
    tb.gps_time(1_800_000_000.0)
    monkeypatch.setattr(timebase, "DEFAULT", tb)
    ev = EventMsg(vessel_id="v", kind="x")
    assert (ev.time, ev.time_source, ev.mission_time) == (1_800_000_000.0, "gps", 42.5)
    again = EventMsg.model_validate_json(ev.to_json())  # as the shore reads it: kept
    assert (again.time, again.time_source, again.mission_time) == (1_800_000_000.0, "gps", 42.5)

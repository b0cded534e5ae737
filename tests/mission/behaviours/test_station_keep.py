"""STATION_KEEPING holds still at the point for the hold time, then begins the sample record
and switches the pump on (the record first, so a crash between the two leaves evidence);
drifting off goes back to TRANSIT; a pump that will not start is tried `mission.pump_attempts`
times, then the task fails."""

from usvd.mission.behaviours import Next, StationKeep
from usvd.mission.state import MissionState as S
from usvd.pump import PumpFailed

from .fake import Fake, Pump, task


def holding(**kw) -> Fake:
    return Fake(state=S.STATION_KEEPING, task=task(), pos=(50.5, 0.5), **kw)


def test_entering_holds_in_loiter_from_now():
    ctx = holding()
    StationKeep().enter(ctx, "arrived")
    assert ctx.visit.hold_since == 100.0 and ctx.autopilot.calls == [("mode", "LOITER")]


def test_after_the_hold_time_the_pump_starts_and_the_sample_begins():
    ctx, b = holding(), StationKeep()
    b.enter(ctx, "arrived")
    ctx.t += 9.9  # mission.hold_still_s is 10 s
    assert b.step(ctx) is None and ctx.autopilot.actions == []
    ctx.t += 0.1
    assert b.step(ctx) is None
    assert [what for what, _ in ctx.autopilot.actions] == ["start pump"]
    ctx.autopilot.run_actions()
    assert ctx.pump.switched == [True]
    assert ctx.store.calls == [
        ("begin_sample", "t1", 0.5, "pending"),
        ("confirm_sample", "s1", "relay"),
    ]
    assert ctx.visit.sample_id == "s1"
    assert ctx.went == [Next(S.SAMPLING, "held still, pump on (relay)")]


def test_the_tasks_own_hold_time_counts():
    ctx, b = holding(), StationKeep()
    ctx.task = task(hold_s=2.0)
    b.enter(ctx, "arrived")
    ctx.t += 2.0
    b.step(ctx)
    assert len(ctx.autopilot.actions) == 1
    ctx.autopilot.close()


def test_a_task_cancelled_or_paused_while_the_pump_started_switches_it_off_again():
    ctx, b = holding(), StationKeep()
    ctx.visit.hold_since = 0.0
    b.step(ctx)
    ctx.state = S.PAUSED
    ctx.autopilot.run_actions()
    assert ctx.pump.switched == [True, False] and ctx.went == []
    assert ctx.store.calls == [
        ("begin_sample", "t1", 0.5, "pending"),
        ("withdraw_sample", "s1", True),
    ]


def test_drifting_two_capture_radii_off_the_point_goes_back_to_transit():
    ctx = holding()
    ctx.pos = (50.0, 4.1)
    assert StationKeep().step(ctx) == Next(S.TRANSIT, "drifted off the point")
    assert ctx.kinds == ["drifted"] and ctx.autopilot.calls == [("mode", "GUIDED")]


def test_a_refused_pump_is_tried_again_then_fails_the_task_with_the_autopilots_answer():
    refused = PumpFailed(5, True, "accepted, but the relay did not report on")
    ctx, b = holding(pump=Pump(fails=refused)), StationKeep()
    ctx.visit.hold_since = 0.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert ctx.kinds == ["pump_failed"] and ctx.ended == []
    assert ctx.autopilot.calls == [("relay_off", 5), ("retry_in", 2.0)]  # it may be on
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert ctx.kinds == ["pump_failed", "pump_failed"]
    assert ctx.ended == [f"failed: pump did not start in 2 attempts: {refused}"]
    # each attempt's record, written before the relay command, stays as 'failed' (it was
    # accepted: the pump may have run)
    attempt = [("begin_sample", "t1", 0.5, "pending"), ("withdraw_sample", "s1", True)]
    assert ctx.store.calls == attempt * 2


def test_a_pump_the_autopilot_refused_withdraws_its_record():
    refused = PumpFailed(5, True, "MAV_CMD_DO_SET_RELAY: MAV_RESULT_FAILED", refused=True)
    ctx, b = holding(pump=Pump(fails=refused)), StationKeep()
    ctx.visit.hold_since = 0.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert ctx.kinds == ["pump_failed"]
    assert ctx.autopilot.calls == [("retry_in", 2.0)]  # refused: nothing to switch off
    assert ctx.store.calls == [
        ("begin_sample", "t1", 0.5, "pending"),
        ("withdraw_sample", "s1", False),
    ]


def test_resuming_holds_still_from_the_start_again():
    ctx = holding()
    ctx.visit.hold_since = 0.0
    assert StationKeep().resume(ctx) is None
    assert ctx.visit.hold_since == 100.0 and ctx.autopilot.calls == [("mode", "LOITER")]

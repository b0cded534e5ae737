"""SAMPLING pumps for the pump time on the mission clock, then stops the pump, records the
sample and ends the task."""

from usvd.mission.behaviours import Next, Sample
from usvd.mission.state import MissionState as S

from .fake import Fake, task


def sampling(**kw) -> Fake:
    ctx = Fake(state=S.SAMPLING, task=task(**kw), pos=(50.0, 1.5))
    ctx.visit.sample_id = "s1"
    return ctx


def test_after_the_pump_time_the_pump_stops_and_the_sample_is_recorded():
    ctx, b = sampling(), Sample()
    b.enter(ctx, "held still, pump on (relay)")
    ctx.t += 29.9  # mission.pump_s is 30 s
    assert b.step(ctx) is None and ctx.autopilot.actions == []
    ctx.t += 0.1
    b.step(ctx)
    assert [what for what, _ in ctx.autopilot.actions] == ["stop pump"]
    ctx.autopilot.run_actions()
    assert ctx.pump.switched == [False]
    assert ctx.store.calls == [("finish_sample", "s1", True, "relay 5 on for 30 s")]
    assert ctx.samples_taken == 1 and ctx.ended == ["sample taken"]
    assert ctx.events == [("sample_taken", "sample s1 at 1.5 m from the point")]


def test_the_tasks_own_pump_time_counts():
    ctx, b = sampling(pump_s=5.0), Sample()
    b.enter(ctx, "pump on")
    ctx.t += 5.0
    b.step(ctx)
    assert len(ctx.autopilot.actions) == 1
    ctx.autopilot.close()


def test_after_a_pause_the_point_is_sampled_again():
    """A pause stopped the pump (the helm switches it off): back to the point, a new sample."""
    ctx = sampling()
    assert Sample().resume(ctx) == Next(
        S.PLANNING, "resume: the pump stopped in the pause, sampling again"
    )

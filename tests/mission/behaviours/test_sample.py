"""SAMPLING pumps for the pump time on the mission clock holding the point, then stops the pump,
records the sample where its water came from (the mean of the estimate over the pump time) and
ends the task; a boat pushed out of the sample radius meanwhile is driven back and the sample
marked."""

import numpy as np
import pytest

from usvd.mission.behaviours import Next, Sample
from usvd.mission.state import MissionState as S

from .fake import Fake, task


def sampling(**kw) -> Fake:
    ctx = Fake(state=S.SAMPLING, task=task(**kw), pos=(50.0, 0.3))
    ctx.visit.sample_id, ctx.visit.target = "s1", ctx.point  # held there by STATION_KEEPING
    ctx.visit.sent_at = ctx.t - 1.0  # which sent it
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
    assert ctx.events == [("sample_taken", "sample s1 at 0.30 m from the point")]


def test_the_record_is_the_mean_of_the_estimate_over_the_pump_time_and_how_far_it_strayed():
    ctx, b = sampling(), Sample()
    b.enter(ctx, "pump on")
    for y in (0.1, 0.2, 0.3, 0.4):  # drifting north along the station's meridian, 0..30 s
        ctx.pos = (50.0, y)
        b.step(ctx)
        ctx.t += 10.0
    assert len(ctx.autopilot.actions) == 1  # the pump off, at 30 s
    ctx.autopilot.run_actions()
    where = ctx.store.where
    assert (where.x, where.y) == pytest.approx((50.0, 0.25))
    assert where.lat == pytest.approx(47.0 + 0.25e-5) and where.lon == pytest.approx(8.0 + 50e-5)
    assert np.allclose(where.cov, [[0.01, 0.0], [0.0, 0.01]])  # the estimates' own
    assert where.stray_m == pytest.approx(0.4)
    assert ctx.events == [("sample_taken", "sample s1 at 0.25 m from the point")]


def test_pushed_out_of_the_sample_radius_the_boat_is_driven_back_and_the_sample_marked():
    ctx, b = sampling(), Sample()
    b.enter(ctx, "pump on")
    b.step(ctx)
    assert ctx.autopilot.gotos == []  # on the point: the autopilot holds it
    ctx.pos, ctx.t = (50.0, 0.8), ctx.t + 2.0
    b.step(ctx)
    assert ctx.autopilot.gotos == []  # just off: Rover's loiter drives it back itself
    ctx.pos, ctx.t = (50.0, 1.2), ctx.t + 3.0  # twice the sample radius off: not holding it
    b.step(ctx)
    ctx.t += 5.0
    b.step(ctx)
    assert ctx.autopilot.gotos == [(50.0, 0.0)] * 2  # back onto the point, again a second on
    assert ctx.kinds == ["strayed"]  # said once
    assert ctx.pump.switched == []  # the pump runs on
    ctx.pos, ctx.t = (50.0, 0.1), ctx.t + 20.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert ctx.store.calls == [
        ("finish_sample", "s1", True, "relay 5 on for 30 s; strayed 1.20 m from the station")
    ]
    assert ctx.store.where.stray_m == pytest.approx(1.2)


def test_the_estimates_own_jitter_at_the_station_is_not_a_stray():
    # a boat held on the point, its estimate jumping 0.6 m either side of it tick to tick (the
    # GPS white noise it follows) and once 0.9 m off for half a second: not strayed
    ctx, b = sampling(), Sample()
    b.enter(ctx, "pump on")
    t0 = ctx.t
    for i in range(300):
        ctx.pos = (50.0 + (0.6 if i % 2 else -0.6), 0.9 if 100 <= i < 105 else 0.0)
        ctx.t = t0 + 0.1 * i
        b.step(ctx)
    ctx.t = t0 + 30.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert "strayed" not in ctx.kinds
    assert ctx.store.calls[0] == ("finish_sample", "s1", True, "relay 5 on for 30 s")
    assert ctx.store.where.stray_m < 0.2


class Water:
    """The water service's statistics over a time range, as the store gives them."""

    def __init__(self, stats) -> None:
        self.asked, self._stats = [], stats

    async def stats(self, since, until):
        self.asked.append((since, until))
        return self._stats


def test_the_sample_keeps_the_water_of_its_pump_time():
    temp = {"mean": 17.23456, "min": 17.1, "max": 17.4, "n": 30, "unit": "degC"}
    ctx, b = sampling(), Sample()
    ctx.water = Water({"temperature": temp})
    b.enter(ctx, "pump on")
    ctx.t += 30.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert ctx.water.asked == [(70.0, 100.0)]  # the record's pump time on the mission clock
    assert ctx.store.calls[-1] == ("set_sample_water", "s1", {"temperature": temp})
    assert ctx.ended == ["sample taken"]


def test_without_water_data_the_sample_is_taken_as_before():
    ctx, b = sampling(), Sample()
    ctx.water = Water({})
    b.enter(ctx, "pump on")
    ctx.t += 30.0
    b.step(ctx)
    ctx.autopilot.run_actions()
    assert [c[0] for c in ctx.store.calls] == ["finish_sample"] and ctx.samples_taken == 1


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

"""IDLE starts the queue's next task once the pose is good to drive on, never while halted."""

from usvd.mission.behaviours import Idle, Next
from usvd.mission.state import MissionState as S

from .fake import Fake, Store, task


def test_the_next_queued_task_is_made_ready_marked_active_and_planned():
    ctx = Fake(store=Store([task("t1")]))
    assert Idle().step(ctx) is None
    assert [what for what, _ in ctx.autopilot.actions] == ["start task t1"]
    ctx.autopilot.run_actions()
    assert ctx.autopilot.calls == [("speed_for", None), ("prepare",)]  # no campaign speed
    assert ctx.store.calls == [("mark_active", "t1")] and ctx.task.task_id == "t1"
    assert ctx.went == [Next(S.PLANNING, "task_start")]


def test_nothing_starts_while_halted_without_a_pose_or_with_an_empty_queue():
    for ctx in (
        Fake(store=Store([task()]), halted=True),
        Fake(store=Store([task()]), ready_to_drive=False),
        Fake(store=Store([])),
    ):
        assert Idle().step(ctx) is None
        assert ctx.autopilot.actions == [] and ctx.store.calls == []

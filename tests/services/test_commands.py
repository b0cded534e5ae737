"""An action the mission asks for runs off the tick; one that fails, however it fails, is said
as `command_refused` and holds new actions back for a while, and the daemon's loop goes on."""

from __future__ import annotations

import asyncio
import sqlite3

from usvd.autopilot import CommandError
from usvd.geo import LocalFrame
from usvd.services.commands import AutopilotCommands


def commands(events: list) -> AutopilotCommands:
    # `run` never touches the link: the actions it is given do
    def event(*args, **kw) -> None:
        events.append((args, kw))

    return AutopilotCommands(None, LocalFrame(47.0, 8.0), 1.5, event)


def run(cmds: AutopilotCommands, coro) -> None:
    async def go():
        cmds.run(coro, "start task t1")
        await cmds.action

    asyncio.run(go())


def test_a_refused_command_is_said_and_holds_new_actions_back():
    events: list = []
    cmds = commands(events)

    async def refused():
        raise CommandError("MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_DENIED", ["PreArm: fence"])

    run(cmds, refused())
    message = "start task t1: MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED (PreArm: fence)"
    assert events == [(("command_refused", message),
                       {"severity": "warning"})]  # fmt: skip
    assert cmds.waiting


def test_an_action_that_fails_otherwise_is_said_as_an_error_and_tried_again_later(caplog):
    """A store write on a full disk raised out of the action (CI saw `Task exception was never
    retrieved`): now said, logged with its traceback, and backed off like a refusal."""
    events: list = []
    cmds = commands(events)

    async def disk_full():
        raise sqlite3.OperationalError("database or disk is full")

    run(cmds, disk_full())
    [((kind, message), kw)] = events
    assert kind == "command_refused" and kw == {"severity": "error"}
    assert message == "start task t1: OperationalError: database or disk is full"
    assert cmds.waiting and cmds.action.exception() is None
    assert "start task t1 failed" in caplog.text and "Traceback" in caplog.text


def test_a_good_action_clears_the_back_off():
    events: list = []
    cmds = commands(events)

    async def ok():
        pass

    run(cmds, ok())
    assert events == [] and not cmds.waiting

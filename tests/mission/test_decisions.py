"""The failsafe / shore-verb table has a row for every action `[failsafe]` may name."""

from typing import get_args

from usvd.config import FailsafeAction
from usvd.mission.decisions import DECISIONS


def test_every_configurable_failsafe_action_has_a_decision():
    assert set(DECISIONS) == set(get_args(FailsafeAction))

"""Telling the autopilot's own mode changes from the daemon's."""

from usvd.control.takeover import ModeWatch, recent_warnings


def test_a_change_the_daemon_did_not_ask_for_is_the_autopilots_own():
    w = ModeWatch()
    assert w.update("MANUAL", None, True) is None  # the first mode seen
    assert w.update("GUIDED", "GUIDED", True) is None  # asked for
    assert w.update("GUIDED", "GUIDED", True) is None
    assert w.update("HOLD", "GUIDED", True) == ("GUIDED", "HOLD")  # EKF failsafe, a pilot...
    assert w.update("HOLD", "GUIDED", True) is None  # said once
    assert w.update("LOITER", "LOITER", True) is None


def test_after_a_link_loss_the_first_mode_is_taken_as_it_is():
    w = ModeWatch()
    w.update("GUIDED", "GUIDED", True)
    assert w.update("UNKNOWN", "GUIDED", True) is None
    assert w.update("GUIDED", "GUIDED", False) is None  # link down
    assert w.update("HOLD", "GUIDED", True) is None  # back, already in HOLD: the baseline
    assert w.update("MANUAL", "GUIDED", True) == ("HOLD", "MANUAL")


def test_recent_warnings_are_the_autopilots_word_on_why():
    texts = [(1.0, 2, "old news"), (9.0, 6, "EKF3 IMU0 stopped aiding"), (9.5, 2, "EKF failsafe!")]
    assert recent_warnings(texts, now=10.0) == ["EKF failsafe!"]
    assert recent_warnings(texts, now=10.0, window_s=20.0) == ["old news", "EKF failsafe!"]

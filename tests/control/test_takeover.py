"""Telling the autopilot's own mode changes from the daemon's."""

from usvd.control.takeover import OURS_S, TEXT_LEAD_S, ModeChange, ModeWatch, warnings_since


def test_a_change_to_a_mode_not_asked_for_lately_is_the_autopilots_own():
    w = ModeWatch()
    assert w.update("MANUAL", None, True, 1.0) is None  # the first mode seen
    assert w.update("GUIDED", 1.5, True, 2.0) is None  # asked for
    assert w.update("GUIDED", 1.5, True, 3.0) is None
    # EKF failsafe, a pilot...: `since` is when GUIDED was last seen
    assert w.update("HOLD", None, True, 4.0) == ModeChange("GUIDED", "HOLD", 3.0)
    assert w.update("HOLD", None, True, 5.0) is None  # said once
    assert w.update("LOITER", 5.5, True, 6.0) is None
    # asked for long ago (a refused request, say): the autopilot's own now
    assert w.update("GUIDED", 1.5, True, 1.5 + OURS_S + 1.0).mode == "GUIDED"


def test_two_requests_on_their_way_are_both_the_daemons():
    """A failsafe's LOITER lands after a resume already asked for GUIDED: still ours."""
    w = ModeWatch()
    w.update("HOLD", None, True, 1.0)
    requests = {"LOITER": 1.2, "GUIDED": 1.4}
    assert w.update("LOITER", requests["LOITER"], True, 2.0) is None
    assert w.update("GUIDED", requests["GUIDED"], True, 3.0) is None


def test_after_a_link_loss_the_first_mode_is_taken_as_it_is():
    w = ModeWatch()
    w.update("GUIDED", 0.5, True, 1.0)
    assert w.update("UNKNOWN", None, True, 2.0) is None
    assert w.update("GUIDED", 0.5, False, 3.0) is None  # link down
    assert w.update("HOLD", None, True, 4.0) is None  # back, already in HOLD: the baseline
    assert w.update("MANUAL", None, True, 5.0).previous == "HOLD"


def test_the_autopilots_warnings_around_the_change_say_why():
    texts = [(1.0, 2, "old news"), (9.0, 6, "EKF3 IMU0 stopped aiding"), (9.5, 2, "EKF failsafe!")]
    assert warnings_since(texts, since=9.0) == ["EKF failsafe!"]  # info (6) is left out
    assert warnings_since(texts, since=1.0 + TEXT_LEAD_S) == ["old news", "EKF failsafe!"]

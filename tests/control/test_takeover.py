"""Telling the autopilot's own mode changes from the daemon's."""

from usvd.control.takeover import PENDING_S, TEXT_LEAD_S, ModeChange, ModeWatch, warnings_since


def test_a_change_to_a_mode_not_asked_for_lately_is_the_autopilots_own():
    w = ModeWatch()
    assert w.update("MANUAL", None, True, 1.0) is None  # the first mode seen
    assert w.update("GUIDED", 1.5, True, 2.0) is None  # asked for
    assert w.update("GUIDED", 1.5, True, 3.0) is None
    # EKF failsafe, a pilot...: `since` is when GUIDED was last seen
    assert w.update("HOLD", None, True, 4.0) == ModeChange("GUIDED", "HOLD", 3.0)
    assert w.update("HOLD", None, True, 5.0) is None  # said once
    assert w.update("LOITER", 5.5, True, 6.0) is None
    # GUIDED's request was used up when GUIDED was shown: coming back to it is the autopilot's
    assert w.update("GUIDED", 1.5, True, 7.0) == ModeChange("LOITER", "GUIDED", 6.0)
    # a request long unanswered (refused, say) explains nothing any more
    assert w.update("RTL", 8.0, True, 8.0 + PENDING_S + 1.0).mode == "RTL"


def test_two_requests_on_their_way_are_both_the_daemons():
    """A failsafe's LOITER lands after a resume already asked for GUIDED: still ours."""
    w = ModeWatch()
    w.update("HOLD", None, True, 1.0)
    requests = {"LOITER": 1.2, "GUIDED": 1.4}
    assert w.update("LOITER", requests["LOITER"], True, 2.0) is None
    assert w.update("GUIDED", requests["GUIDED"], True, 3.0) is None


def test_a_change_seen_late_by_a_loaded_daemon_is_still_its_own():
    w = ModeWatch()
    w.update("LOITER", None, True, 1.0)
    assert w.update("GUIDED", 2.0, True, 18.0) is None  # requested at 2 s, seen at 18 s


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

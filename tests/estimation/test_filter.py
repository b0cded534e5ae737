"""PoseFilter as a specification: convergence, outliers, outages, time rules, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.sensors import GpsModel
from sim.tracks import transit
from tests.estimation.conftest import FRAME, Drive
from usvd.estimation import FIX_2D, FIX_3D, FIX_NO_FIX, GpsFix, Heading, Imu, Propulsion
from usvd.estimation.filter import FilterConfig, InitialGuess, PoseFilter


def _anchored_filter() -> PoseFilter:
    filt = PoseFilter(FRAME)
    lat, lon = FRAME.to_geodetic(10.0, 20.0)
    filt.update(GpsFix(-0.2, lat, lon, 2.5, vel_n=0.0, vel_e=0.0, vel_acc=0.1))
    filt.update(GpsFix(0.0, lat, lon, 2.5, vel_n=0.0, vel_e=0.0, vel_acc=0.1))
    filt.update(Heading(0.0, 0.0, 0.05))
    for k in range(1, 50):
        filt.update(Imu(k * 0.02, 0.0))
    return filt


def _snapshot(filt: PoseFilter):
    est = filt.estimate()
    return est.state.copy(), est.covariance.copy(), filt.time


def _assert_unchanged(filt: PoseFilter, snap) -> None:
    state, cov, t = _snapshot(filt)
    assert t == snap[2]
    np.testing.assert_array_equal(state, snap[0])
    np.testing.assert_array_equal(cov, snap[1])


def test_a_slow_gps_error_told_smaller_takes_its_variance_back_out():
    """The slow GPS error's model follows what the fixes show: larger, the position is as
    uncertain as the error (Schmidt); smaller again, that variance comes back out, as far as
    the covariance holds it (no ratchet that keeps the largest error ever believed)."""
    filt = _anchored_filter()
    start = filt.estimate().covariance[:2, :2].trace()
    filt._set_gps_error(3.0, 60.0)
    grown = filt.estimate().covariance
    assert grown[:2, :2].trace() > start + 2 * (9.0 - 1.0)
    filt._set_gps_error(0.5, 60.0)
    shrunk = filt.estimate().covariance
    assert shrunk[:2, :2].trace() < start + 2 * 0.5  # of the 2 x 8.5 m^2 added, all but 1
    assert np.linalg.eigvalsh(shrunk).min() > 0.0


# --- convergence ---------------------------------------------------------------------------
def test_first_fix_anchors_then_the_filter_beats_raw_gps(track):
    filt = PoseFilter(FRAME)
    assert filt.estimate().health == "lost" and math.isnan(filt.estimate().x)
    drive = Drive(filt, track)
    drive.run_until(0.1)  # the first fix reaches the autopilot 0.1 s after it was measured
    assert drive.gps_verdicts[0][1].reason == "init_wait" and not filt.anchored
    drive.run_until(0.3)
    assert drive.gps_verdicts[1][1].reason == "init" and filt.anchored
    drive.run_until(30.0)
    errors = []
    while drive.k < len(track.t) - 1:
        drive.run_until(track.t[drive.k] + 1.0)
        errors.append(drive.error()[0])
    assert np.sqrt(np.mean(np.square(errors))) < 0.6 * 2.6 * math.sqrt(2)
    assert drive.error()[1] < math.radians(3)
    assert filt.estimate().health == "ok"


def test_converges_from_a_bad_but_honest_initial_guess(track):
    guess = InitialGuess(
        t=0.0,
        x=track.x[0] + 60.0,
        y=track.y[0] - 40.0,
        heading=track.heading[0] + math.radians(100),
        speed=0.0,
        sigma_pos_m=80.0,
        sigma_heading_rad=math.pi,
        sigma_speed=2.0,
    )
    filt = PoseFilter(FRAME, initial=guess)
    drive = Drive(filt, track, seed=4)
    drive.run_until(30.0)
    pos, heading, _ = drive.error()
    assert pos < 3.0 and heading < math.radians(3)
    assert filt.counts()["gps"].get("reanchor", 0) == 0  # it converged, no re-anchor needed


def test_overconfident_wrong_guess_is_reanchored_after_n_rejections(track):
    guess = InitialGuess(0.0, track.x[0] + 300.0, track.y[0], track.heading[0], 2.0, 1.0)
    filt = PoseFilter(FRAME, config=FilterConfig(reanchor_after=10), initial=guess)
    drive = Drive(filt, track, seed=5)
    drive.run_until(5.0)
    reasons = [v.reason for _, v, _ in drive.gps_verdicts]
    assert reasons[:9] == ["gate"] * 9
    assert reasons[9] == "reanchor" and drive.gps_verdicts[9][1].event == "reanchor"
    assert all(r == "ok" for r in reasons[10:])
    assert drive.error()[0] < 5.0


# --- outliers ------------------------------------------------------------------------------
def test_multipath_jumps_are_all_rejected_and_good_fixes_kept(track):
    gps = GpsModel(FRAME, seed=6, outlier_rate=0.05)
    filt = PoseFilter(FRAME)
    drive = Drive(filt, track, gps=gps, seed=6)
    drive.run_until(track.t[-1])
    outliers = [v for t, v, jump in drive.gps_verdicts if jump and t > 5.0]
    good = [v for t, v, jump in drive.gps_verdicts if not jump and t > 5.0]
    assert len(outliers) > 30
    assert all(not v.accepted and v.reason == "gate" for v in outliers)
    assert sum(v.accepted for v in good) / len(good) > 0.99
    assert all(v.velocity.accepted for v in outliers)  # Doppler velocity is still fine
    assert drive.error()[0] < 3.0


# --- outage --------------------------------------------------------------------------------
def test_dead_reckons_through_a_30s_outage_and_recovers(track):
    """With the gyro alone (an IMU without accelerometers) the speed is held as it was."""
    gps = GpsModel(FRAME, seed=7, outages=((100.0, 130.0),))
    filt = PoseFilter(FRAME)
    drive = Drive(filt, track, gps=gps, seed=7, accel=False)
    drive.run_until(99.9)
    sigma_before = filt.estimate().sigma_pos_m
    sigmas = []
    while track.t[drive.k] < 129.9:
        drive.run_until(min(track.t[drive.k] + 1.0, 129.9))
        sigmas.append(filt.estimate().sigma_pos_m)
    est = filt.estimate()
    assert est.health in ("degraded", "lost") and any("no GPS" in r for r in est.health_reasons)
    assert all(b > a for a, b in zip(sigmas, sigmas[1:], strict=False)) and sigmas[0] > sigma_before
    pos, _, e = drive.error()
    assert pos < 10.0
    assert math.sqrt(e @ np.linalg.solve(est.covariance[:2, :2], e)) < 3.0
    outage = [v for t, v, _ in drive.gps_verdicts if 100.0 <= t < 130.0]
    assert outage and all(v.reason == "no_fix" for v in outage)
    drive.run_until(132.0)
    back = [(t, v) for t, v, _ in drive.gps_verdicts if t >= 130.0]
    assert back[0][1].accepted  # the first fix after the outage is taken
    drive.run_until(140.0)
    assert filt.estimate().health == "ok" and drive.error()[0] < 3.0


# --- time rules ----------------------------------------------------------------------------
def test_a_message_older_than_the_filter_is_dropped_not_applied_backwards():
    filt = _anchored_filter()
    snap = _snapshot(filt)
    lat, lon = FRAME.to_geodetic(50.0, 50.0)
    v = filt.update(GpsFix(0.5, lat, lon, 2.5))  # older than the last gyro (0.98 s)
    assert not v.accepted and v.reason == "stale"
    _assert_unchanged(filt, snap)
    assert filt.counts()["gps"]["stale"] == 1


def test_time_going_backwards_duplicates_and_jumps_are_refused():
    filt = _anchored_filter()
    snap = _snapshot(filt)
    assert filt.update(Imu(0.5, 0.0)).reason == "time_backwards"
    assert filt.update(Imu(0.98, 0.0)).reason == "duplicate"
    assert filt.update(Imu(500.0, 0.0)).reason == "time_jump"
    assert filt.update(Heading(1e9, 0.0, 0.1)).reason == "time_jump"
    _assert_unchanged(filt, snap)
    assert filt.update(Imu(1.0, 0.0)).accepted
    with pytest.raises(ValueError, match="before"):
        filt.predict_to(0.5)


def test_a_clock_that_restarts_for_good_is_followed_after_n_messages():
    filt = _anchored_filter()  # gyro clock at ~1 s; the autopilot reboots, its clock -> 0
    verdicts = [filt.update(Imu(0.1 + 0.02 * k, 0.0)) for k in range(10)]
    assert all(v.reason == "time_backwards" for v in verdicts[:9])
    assert verdicts[9].accepted and verdicts[9].event == "clock_reset"
    assert filt.time == pytest.approx(0.1 + 0.18)
    assert filt.counts()["clock"]["clock_reset"] == 1
    assert filt.update(Imu(0.3, 0.0)).accepted
    lat, lon = FRAME.to_geodetic(10.0, 20.0)
    assert filt.update(GpsFix(0.4, lat, lon, 2.5)).accepted  # GPS follows the new clock too


def test_estimate_at_a_later_time_extrapolates_without_changing_the_filter(track):
    filt = PoseFilter(FRAME)
    drive = Drive(filt, track, accel=False)  # a held wave's acceleration would move it on
    drive.run_until(20.0)
    snap = _snapshot(filt)
    now, later = filt.estimate(), filt.estimate(filt.time + 2.0)
    _assert_unchanged(filt, snap)
    assert later.t == pytest.approx(now.t + 2.0)
    moved = math.hypot(later.x - now.x, later.y - now.y)
    assert moved == pytest.approx(2.0 * now.speed, rel=0.05)
    assert later.sigma_pos_m > now.sigma_pos_m
    with pytest.raises(ValueError):
        filt.estimate(filt.time - 1.0)


def test_an_accelerometer_reading_drives_the_speed_only_until_it_goes_stale():
    """A link gap leaves the last reading held: it must not push the speed on for the gap."""
    filt = PoseFilter(FRAME, initial=InitialGuess(0.0, 0.0, 0.0, 0.0, speed=0.0))
    surge = (1.0, 0.0, -9.81)  # 1 m/s^2 forward, level
    for i in range(1, 11):  # 1 s of 10 Hz IMU
        assert filt.update(Imu(0.1 * i, 0.0, accel=surge)).accepted
    end = filt.time
    hold = FilterConfig().accel_hold_s
    assert filt.estimate(end).speed == pytest.approx(1.0, abs=0.15)
    assert filt.estimate(end + 30.0).speed == pytest.approx(1.0 + hold, abs=0.15)
    assert filt.update(Imu(end + 30.0, 0.0)).accepted  # the first sample after the gap
    assert filt.estimate().speed == pytest.approx(1.0 + hold, abs=0.15)


# --- bad input -----------------------------------------------------------------------------
def _fix(**kw) -> GpsFix:
    lat, lon = FRAME.to_geodetic(12.0, 21.0)
    base = {"t": 1.5, "lat": lat, "lon": lon, "h_acc_m": 2.5, "vel_n": 0.0, "vel_e": 0.0}
    return GpsFix(**(base | kw))


@pytest.mark.parametrize(
    ("message", "reason"),
    [
        (_fix(lat=math.nan), "not_finite"),
        (_fix(lon=math.inf), "not_finite"),
        (_fix(h_acc_m=math.nan), "not_finite"),
        (_fix(vel_n=math.nan), "not_finite"),
        (_fix(t=math.nan), "not_finite"),
        (_fix(fix_type=FIX_NO_FIX), "no_fix"),
        (_fix(fix_type=0), "no_fix"),
        (_fix(lat=91.0), "invalid"),
        (_fix(h_acc_m=0.0), "invalid"),
        (_fix(h_acc_m=1e154), "invalid"),
        (_fix(vel_acc=-1.0), "invalid"),
        (_fix(vel_n=1e200), "invalid"),
        (_fix(vel_e=None), "invalid"),
        # wrong types from a careless source are refused too, not raised as TypeError
        (_fix(lat=None), "invalid"),
        (_fix(lon="8.1"), "invalid"),
        (_fix(fix_type=None), "invalid"),
        (_fix(h_acc_m=True), "invalid"),
        (
            _fix(
                lat=FRAME.to_geodetic(10_000.0, 20.0)[0], lon=FRAME.to_geodetic(10_000.0, 20.0)[1]
            ),
            "far_jump",
        ),
        (_fix(lat=FRAME.lat0 + 1.0), "out_of_area"),
        (Imu(1.5, math.nan), "not_finite"),
        (Imu(1.5, math.inf), "not_finite"),
        (Imu(1.5, 50.0), "out_of_range"),
        (Imu(math.inf, 0.0), "not_finite"),
        (Imu(1.5, None), "invalid"),
        (Heading(1.5, math.nan, 0.05), "not_finite"),
        (Heading(1.5, 0.0, 0.0), "invalid"),
        (Heading(1.5, 0.0, 1e154), "invalid"),
        (Heading(1.5, 0.0, math.inf), "not_finite"),
        (Heading(1.5, 0.0, None), "invalid"),
    ],
)
def test_bad_input_is_refused_with_its_reason_and_never_poisons_the_state(message, reason):
    filt = _anchored_filter()
    snap = _snapshot(filt)
    verdict = filt.update(message)
    assert not verdict.accepted and verdict.reason == reason
    kind = verdict.kind
    assert filt.counts()[kind][reason] == 1
    _assert_unchanged(filt, snap)
    est = filt.estimate()
    assert np.isfinite(est.state).all() and np.isfinite(est.covariance).all()
    assert est.x == pytest.approx(10.0, abs=1.0) and est.y == pytest.approx(20.0, abs=1.0)
    assert filt.update(_fix(t=2.0)).accepted  # and the filter carries on


def test_a_10km_jump_is_never_reanchored_onto():
    filt = _anchored_filter()
    lat, lon = FRAME.to_geodetic(10_000.0, 20.0)
    verdicts = [filt.update(GpsFix(1.0 + 0.2 * k, lat, lon, 2.5)) for k in range(30)]
    assert all(v.reason == "far_jump" for v in verdicts)
    assert abs(filt.estimate().x - 10.0) < 10.0


def test_unknown_message_types_are_a_programming_error():
    with pytest.raises(TypeError, match="GpsFix"):
        PoseFilter(FRAME).update("GPS_RAW_INT")  # type: ignore[arg-type]


def test_counts_cover_every_message():
    filt = _anchored_filter()
    filt.update(Imu(1.2, math.nan))
    counts = filt.counts()
    assert counts["imu"] == {"ok": 49, "not_finite": 1}
    assert counts["gps"] == {"init_wait": 1, "init": 1} and counts["heading"] == {"ok": 1}


def test_a_multipath_first_fix_does_not_become_the_anchor():
    filt = PoseFilter(FRAME)
    jump = FRAME.to_geodetic(30.0, 0.0)
    good = [FRAME.to_geodetic(0.5 * k, 0.0) for k in range(3)]
    assert filt.update(GpsFix(0.0, *jump, 2.5)).reason == "init_wait"
    assert filt.update(GpsFix(0.2, *good[0], 2.5)).reason == "init_wait"  # disagrees with the jump
    assert filt.update(GpsFix(0.4, *good[1], 2.5)).reason == "init"
    assert abs(filt.estimate().x - 0.5) < 0.01


def test_gps_reanchors_only_onto_fixes_that_agree_with_each_other():
    filt = _anchored_filter()  # at (10, 20), confident
    t = 1.0
    for k in range(12):  # the truth is now 100 m east, but every other fix is a wild jump
        x = 110.0 if k % 2 else 10.0 + 60.0 * (k % 4 - 1)
        verdict = filt.update(GpsFix(t + 0.2 * k, *FRAME.to_geodetic(x, 20.0), 2.5))
        assert verdict.reason == "gate"
    # the next fix agrees with the last rejected one (110 m): now it re-anchors
    verdict = filt.update(GpsFix(t + 0.2 * 12, *FRAME.to_geodetic(110.0, 20.0), 2.5))
    assert verdict.reason == "reanchor" and verdict.event == "reanchor"
    assert abs(filt.estimate().x - 110.0) < 1.0


def test_a_2d_fix_counts_for_less_than_a_3d_one():
    gains = {}
    for fix_type in (FIX_2D, FIX_3D):
        filt = _anchored_filter()
        before = filt.estimate().x
        filt.update(GpsFix(1.0, *FRAME.to_geodetic(13.0, 20.0), 2.5, fix_type=fix_type))
        gains[fix_type] = filt.estimate().x - before
    assert 0 < gains[FIX_2D] < 0.5 * gains[FIX_3D]


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
maybe = st.one_of(st.none(), finite_or_not)
# values that pass the plain checks, so the extremes reach the filter arithmetic
soon = st.one_of(finite_or_not, st.floats(0.99, 100.0))
near_lat = st.one_of(finite_or_not, st.floats(FRAME.lat0 - 0.01, FRAME.lat0 + 0.01))
near_lon = st.one_of(finite_or_not, st.floats(FRAME.lon0 - 0.01, FRAME.lon0 + 0.01))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    t=soon,
    lat=near_lat,
    lon=near_lon,
    h_acc=maybe,
    fix_type=st.integers(-5, 10),
    vel_n=maybe,
    vel_e=maybe,
    vel_acc=maybe,
    rate=finite_or_not,
    heading=finite_or_not,
    sigma=finite_or_not,
)
def test_no_input_whatever_its_values_makes_the_state_non_finite(
    t, lat, lon, h_acc, fix_type, vel_n, vel_e, vel_acc, rate, heading, sigma
):
    filt = _anchored_filter()
    for m in (
        GpsFix(t, lat, lon, h_acc, fix_type, None, vel_n, vel_e, vel_acc),
        Imu(t, rate),
        Heading(t, heading, sigma),
    ):
        verdict = filt.update(m)
        assert isinstance(verdict.reason, str)
        est = filt.estimate()
        assert np.isfinite(est.state).all() and np.isfinite(est.covariance).all()
        assert np.all(np.linalg.eigvalsh(est.covariance) > -1e-9)


# --- IMU, receiver latency, the GPS error model, the motors' state ------------------------
@pytest.fixture(scope="module")
def stopping():
    """The transit with the autopilot in HOLD from 8 s into a 30 s GPS outage at 100 s."""
    return transit(seed=3, duration_s=160.0, hold=(108.0, 130.0))


def _outage_end(track, **drive) -> tuple[float, float]:
    """(error m, Mahalanobis distance) at the end of a 30 s outage from 100 s."""
    gps = GpsModel(FRAME, seed=7, outages=((100.0, 130.0),))
    filt = PoseFilter(FRAME)
    run = Drive(filt, track, gps=gps, seed=7, **drive)
    run.run_until(129.9)
    _, _, e = run.error()
    est = filt.estimate()
    return float(np.hypot(*e)), math.sqrt(e @ np.linalg.solve(est.covariance[:2, :2], e))


def test_the_accelerometers_and_the_motors_state_see_a_boat_stop_in_an_outage(stopping):
    """The issue's case: the boat stops in HOLD while the GPS is out. Dead-reckoning at the
    old speed would end ~40 m off; with the accelerometers and the heartbeat's HOLD the
    filter ends within 10 m and inside its own ellipse."""
    error, distance = _outage_end(stopping, propulsion=True)
    assert error < 10.0 and distance < 3.0
    gyro_only, _ = _outage_end(stopping, accel=False)
    assert gyro_only > 2.5 * error and gyro_only > 15.0


def test_a_driving_boat_dead_reckoned_on_its_accelerometers_stays_inside_its_ellipse(track):
    """Driving on through the outage, the speed integrates the accelerometer's errors (its
    bias, the attitude's levelling error): tens of metres in 30 s on this windy, wavy
    transit. The filter must say so: the end error inside its own 99% ellipse."""
    error, distance = _outage_end(track)
    assert distance < math.sqrt(9.21), f"{error:.1f} m off, {distance:.2f} sigma"


def test_a_fix_is_compared_with_where_the_boat_was_when_the_receiver_measured_it():
    """ArduPilot stamps a fix when it arrives, ~0.1 s after the receiver measured it: at
    5 m/s that is 0.5 m. Exact fixes of a boat running east, stamped late, leave no lag in
    the estimate; a filter told there is no latency trails by about speed x latency."""
    lags = {}
    for assumed in (0.1, 0.0):
        filt = PoseFilter(FRAME, FilterConfig(gps_lag_s=assumed))
        filt.update(Heading(0.0, math.pi / 2, 0.01, 0.0, 0.0))
        for k in range(1, 3000):  # 60 s at 50 Hz, 5 m/s east
            t = 0.02 * k
            filt.update(Imu(t, 0.0, (0.0, 0.0, -9.80665)))
            if k % 10 == 5:  # measured 0.1 s before its stamp
                lat, lon = FRAME.to_geodetic(5.0 * (t - 0.1), 0.0)
                filt.update(GpsFix(t, lat, lon, 1.0, vel_n=0.0, vel_e=5.0, vel_acc=0.05))
            if k % 5 == 0:
                filt.update(Heading(t, math.pi / 2, 0.01, 0.0, 0.0))
        lags[assumed] = 5.0 * filt.time - filt.estimate().x
    assert abs(lags[0.1]) < 0.1
    assert lags[0.0] == pytest.approx(0.5, abs=0.15)


def test_levelling_keeps_gravity_out_of_a_pitched_boats_speed():
    """A boat at rest, pitched 5 degrees and rolled 2: the accelerometer reads 0.85 m/s^2
    forward and 0.34 sideways of gravity. Levelled with the attitude's roll and pitch, the
    speed stays at rest through 20 s without GPS."""
    roll, pitch = math.radians(2.0), math.radians(5.0)
    g = 9.80665
    reading = (g * math.sin(pitch), -g * math.cos(pitch) * math.sin(roll),
               -g * math.cos(pitch) * math.cos(roll))  # fmt: skip
    filt = _anchored_filter()
    t = filt.time
    for k in range(1, 1001):
        if k % 5 == 1:  # the attitude first: an unlevelled reading would move the speed
            filt.update(Heading(t + 0.02 * k, 0.0, 0.05, roll, pitch))
        filt.update(Imu(t + 0.02 * k, 0.0, reading))
    assert filt.estimate().speed < 0.05


def test_a_receiver_blind_to_its_slow_error_gets_an_honest_ellipse(track):
    """GPS error correlated over 30 s (2.5 m per axis) from a receiver that claims only its
    white 1 m: the filter measures the slow error from the fixes and says so in its
    covariance (position NEES near 2, >= 95% inside the 99% ellipse)."""
    gps = GpsModel(FRAME, seed=8, sigma_m=1.0, bias_sigma_m=2.5, bias_tau_s=30.0,
                   reported_h_acc_m=1.0)  # fmt: skip
    nees = _position_nees(track, gps, seed=8)
    assert np.mean(nees <= 9.21) >= 0.95 and np.mean(nees) < 4.0


def _position_nees(track, gps: GpsModel, seed: int) -> np.ndarray:
    """The position NEES each second after a 60 s warm-up, the filter fed `gps`."""
    filt = PoseFilter(FRAME)
    run = Drive(filt, track, gps=gps, seed=seed)
    run.run_until(60.0)
    nees = []
    while run.k < len(track.t) - 1:
        run.run_until(track.t[run.k] + 1.0)
        _, _, e = run.error()
        nees.append(float(e @ np.linalg.solve(filt.estimate().covariance[:2, :2], e)))
    return np.array(nees)


def test_the_motors_state_is_counted_and_a_bad_one_refused():
    filt = _anchored_filter()
    assert filt.update(Propulsion(1.0, False)).accepted and filt.driving is False
    assert filt.update(Propulsion(1.1, "yes")).reason == "invalid"  # type: ignore[arg-type]
    assert filt.counts()["propulsion"] == {"invalid": 1, "ok": 1}


def test_a_slow_error_within_an_honest_claim_stays_in_the_ellipse_though_no_lag_shows_it():
    """A receiver that claims its total error (white 2.5 m and 1.5 m per axis that changes
    over 20 min: sqrt(2.5^2 + 1.5^2)) gets, where its fixes show only the white part, the rest
    as a slow error the lags are too short to show: >= 95% inside the 99% ellipse."""
    gps = GpsModel(FRAME, seed=9, sigma_m=2.5, bias_sigma_m=1.5, bias_tau_s=1200.0)
    nees = _position_nees(transit(seed=4, duration_s=300.0), gps, seed=9)
    assert np.mean(nees <= 9.21) >= 0.95 and np.mean(nees) < 4.0, (np.mean(nees <= 9.21),
                                                                  np.mean(nees))  # fmt: skip


def test_on_a_long_straight_windy_leg_the_speed_through_the_water_and_the_current_stay_apart():
    """On a straight leg the GPS sees only the speed through the water plus the current along
    the heading. With the sideways channel high-passed at 2 s the waves' remnants there, with
    the yaw's wobble, ran the speed 1 m/s low and the current as high in 400 s, the filter
    surer of both (speed e^2/P 4.6, full NEES 22). Both must stay within 3 sigma."""
    track = transit(seed=101, duration_s=400.0)  # the bench's windy transit, seed 0, run 1
    filt = PoseFilter(FRAME)
    run = Drive(filt, track, seed=111, propulsion=True)
    worst = 0.0
    for t_end in range(100, 400, 20):
        run.run_until(float(t_end))
        est, k = filt.estimate(), run.k - 1
        sn, cs = math.sin(track.heading[k]), math.cos(track.heading[k])
        e_speed = est.state[3] - track.surge_over_ground[k]
        e_along = est.current[0] * sn + est.current[1] * cs - (
            track.current_e[k] * sn + track.current_n[k] * cs
        )
        worst = max(worst, abs(e_speed) / math.sqrt(est.covariance[3, 3]))
        assert abs(e_speed) < 0.5 and abs(e_along) < 0.5, f"{t_end}: {e_speed:+.2f} {e_along:+.2f}"
    assert worst < 3.0

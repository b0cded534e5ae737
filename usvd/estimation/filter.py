"""PoseFilter: GPS / IMU / heading fusion in local ENU metres, robust to bad fixes and outages.

An extended Kalman filter (filterpy's `ExtendedKalmanFilter` for the state and the predict
step; the gated update written out, see `_apply`) over the boat state of
`usvd.estimation.motion`. EKF rather than UKF: the model is only mildly nonlinear (sin/cos of
the heading in the position and velocity equations), its Jacobians are short and exact, and
the filter runs at IMU rate (50 Hz) where a UKF's 2n+1 = 17 sigma-point evaluations per step
in Python would cost several times more for no measurable accuracy gain.

Rules the filter keeps, whatever it is fed:

- Every input carries its own timestamp. Time only moves forward: a message older than the
  filter's time is dropped ("stale"), one older than the last of its kind is "time_backwards",
  a repeat is "duplicate", one more than `max_gap_s` ahead is "time_jump"; after
  `reanchor_after` consecutive time faults of one kind (an autopilot reboot resets its clock)
  the filter restarts its clock there with inflated uncertainty (event "clock_reset").
- Bad content (NaN / inf, no fix, out-of-range values, a fix `max_jump_m` away from the
  estimate or `max_range_m` from the datum) is refused with a reason before it touches the state.
- The first position comes from two consecutive fixes that agree ("init_wait", then "init"),
  so a multipath jump cannot be the anchor.
- Every update is chi-square gated (`gating.Gate`); after `reanchor_after` consecutive gate
  rejections of one kind the filter re-anchors on that measurement (event "reanchor"; for GPS
  only on a fix that agrees with the rejected one before it).
- Between fixes and through GPS outages the filter dead-reckons on heading, gyro, the
  accelerometer (levelled with the attitude's roll and pitch), the autopilot's throttle (its
  speed through the water, learned from the GPS: throttle.py) and the current, with the
  covariance growing as the process noise says; with its motors stopped (HOLD, disarmed)
  the hull coasts to rest through the water, and at next to no throttle to the speed it was
  seen to make there (the lw state), and the boat drifts with that and the current
  (coasting.py). Without GPS velocity the sideways velocity relaxes to its
  last mean within seconds, as a hull's damped sway does (`_motion`).
- After each turn of `turn_rad` the boat is taken not to slide sideways through the water
  (`_turned`): what tells its speed through the water from the current, which the GPS on a
  straight leg sees only as their sum.
- A GPS fix is stamped when it reached the autopilot; the receiver measured it `gps_lag_s`
  earlier, so it is compared with the state moved back by that lag (at 5 m/s, 0.1 s is 0.5 m).
- An update that would make the state non-finite is undone ("numerical").

All verdicts are counted per kind and reason (`counts()`).
"""

from __future__ import annotations

import math
import numbers
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from usvd.estimation import checks
from usvd.estimation.coasting import Coasting
from usvd.estimation.gating import Gate, chi2_threshold
from usvd.estimation.gps_noise import GpsNoise, NoiseModel
from usvd.estimation.inputs import (
    FIX_2D,
    GpsFix,
    Heading,
    Imu,
    Measurement,
    Propulsion,
    Throttle,
)
from usvd.estimation.matching import InnovationExcess
from usvd.estimation.motion import (
    CE,
    CN,
    DIM,
    GE,
    GN,
    KL,
    KR,
    LW,
    PSI,
    SL,
    B,
    K,
    ProcessNoise,
    R,
    S,
    V,
    X,
    Y,
    ground_velocity,
    transition,
)
from usvd.estimation.throttle import ThrottleSpeed
from usvd.geo import LocalFrame

# Prior standard deviations: the uncertainty of a state nobody has measured yet, and what a
# re-anchor resets a state to before taking the measurement (GPS error: its process sigma).
# The throttle gain's: any hull from a slow catamaran (k ~ 2.4 m/s) to a fast motorboat (10).
PRIOR_SIGMA = np.array(
    [100.0, 100.0, math.pi, 2.0, 0.5, 0.02, 0.5, 0.5, 0.0, 0.0, 0.2, 0.3, 0.2]  # physical
    + [10.0, 2.0, 10.0, 10.0]  # the throttle's: k, sl, kr, kl
    + [0.0]  # the idle hull's speed: its process sigma
)

ACCEPTED = ("ok", "init", "reanchor")

# which states a re-anchor on each kind of measurement forgets
_ANCHORS = {
    "gps": (X, Y, GE, GN),
    "gps_vel": (S, CE, CN, V, SL),
    "imu": (R, B),
    "heading": (PSI,),
    "propulsion": (S, SL, LW),
    "throttle": (K, SL, KR, KL),
    "sway": (V,),
}
_EYE = np.eye(DIM)
_GAINS = {"cruise": K, "low": KL, "astern": KR}  # the throttle's regimes (throttle.py)
_KINDS = {
    GpsFix: "gps",
    Imu: "imu",
    Heading: "heading",
    Propulsion: "propulsion",
    Throttle: "throttle",
}
SHRINK_LIMIT = 0.9  # of P's variance along d, that a smaller slow GPS error may take out
_H_POS = np.zeros((2, DIM))
_H_POS[0, X] = _H_POS[1, Y] = _H_POS[0, GE] = _H_POS[1, GN] = 1.0  # fix = position + GPS error
_H_GYRO = (R, B)  # scalar measurements of a sum of states (see `PoseFilter._apply`)
_H_HEADING = (PSI,)
_H_SWAY = (V,)
# what the speed through the water settles at without thrust: 0 with the motors stopped (the
# leeway the hull then has is unknown: coasting.py's rest sigma), lw at next to no throttle
_H_STOPPED = np.zeros((1, DIM))
_H_STOPPED[0, S] = 1.0
_H_IDLE = _H_STOPPED.copy()
_H_IDLE[0, LW] = -1.0


@dataclass(frozen=True)
class FilterConfig:
    """Tuning and limits of the filter (defaults suit a small survey boat, 5 Hz GPS)."""

    gate_probability: float = 0.999
    reanchor_after: int = 10  # consecutive rejections (2 s of 5 Hz GPS)
    min_fix_type: int = FIX_2D
    default_h_acc_m: float = 5.0  # when the receiver reports no accuracy
    default_vel_acc: float = 0.5  # m/s
    fix_2d_factor: float = 2.0  # a 2D fix (few satellites, poor geometry): sigma x this
    # floors on reported sigmas, so a receiver claiming zero error cannot freeze the filter
    min_h_acc_m: float = 0.01
    min_vel_acc: float = 0.01
    min_heading_sigma_rad: float = 1e-3
    min_slow_gps_error_m: float = 0.3  # floor of the slow GPS error model, per axis
    min_vel_sigma_measured: float = 0.05  # floor of a measured (not reported) velocity noise
    gps_lag_s: float = 0.1  # receiver latency: a fix shows the boat this long before its stamp
    gyro_sigma_rad_s: float = 2e-3  # per sample
    max_gyro_rate_rad_s: float = 5.0
    max_accel_m_s2: float = 100.0  # beyond this an accelerometer reading is not a boat's
    accel_hold_s: float = 0.5  # an accelerometer reading drives the speed this long at most
    stop_tau_s: float = 5.0  # no thrust: the speed beyond its rest decays at least so
    stopped_speed_sigma: float = 0.2  # m/s through the water at rest (wind, waves)
    vel_excess_s: float = 30.0  # memory of the GPS velocity's excess over the model
    throttle_lag_s: float = 1.0  # the hull follows a change of throttle within about this
    min_throttle: float = 0.2  # below, the throttle says nothing of the speed (throttle.py)
    min_low_throttle: float = 0.02  # ahead or astern, below this it says nothing (throttle.py)
    low_settle_s: float = 30.0  # below cruise, the throttle says nothing this long after it
    throttle_speed_sigma: float = 0.2  # m/s: speed through the water about k sqrt(throttle)
    throttle_excess_s: float = 60.0  # memory of what else is in it (waves, wind)
    max_jump_m: float = 1000.0  # fixes farther from the estimate (beyond 6 sigma) are refused
    max_range_m: float = 50_000.0  # fixes farther from the datum are refused
    max_speed_m_s: float = 5.0  # over ground: how far apart two fixes may be and agree
    max_gap_s: float = 60.0
    max_step_s: float = 0.1  # prediction sub-step
    degraded_after_s: float = 2.0  # no GPS position accepted for this long -> degraded
    # no GPS velocity accepted for degraded_after_s: the sideways velocity's memory (motion.py)
    dark_sway_tau_s: float = 2.0
    sway_mean_s: float = 30.0  # the mean it relaxes to: over this long
    # turning by turn_rad or more, the boat's sideways velocity through the water (sway, the
    # waves' orbital motion) is about 0 within sway_sigma_m_s (see `_turned`)
    turn_rad: float = 0.5
    turn_s: float = 10.0  # within this long (a slow swing of the heading is no turn)
    sway_sigma_m_s: float = 0.1
    degraded_sigma_m: float = 5.0
    lost_sigma_m: float = 30.0
    process: ProcessNoise = field(default_factory=ProcessNoise)


@dataclass(frozen=True)
class InitialGuess:
    """A starting pose with its uncertainty, instead of anchoring on the first GPS fix."""

    t: float
    x: float
    y: float
    heading: float
    speed: float = 0.0
    sigma_pos_m: float = 10.0
    sigma_heading_rad: float = 0.5
    sigma_speed: float = 1.0


@dataclass(frozen=True)
class Verdict:
    """What the filter did with one measurement; `event` flags re-anchors and clock resets."""

    accepted: bool
    kind: str
    reason: str
    nis: float | None = None
    velocity: Verdict | None = None  # the GPS velocity part of a fix, judged on its own
    event: str | None = None


@dataclass(frozen=True)
class Estimate:
    """The fused pose at time `t`; x/y/lat/lon are NaN until a first fix anchors the filter."""

    t: float
    lat: float
    lon: float
    x: float
    y: float
    heading: float  # rad clockwise from north, in [-pi, pi]
    speed: float  # over ground, m/s
    course: float  # over ground, rad clockwise from north
    vel_e: float
    vel_n: float
    yaw_rate: float
    gyro_bias: float
    current: tuple[float, float]  # (east, north) drift m/s
    state: np.ndarray
    covariance: np.ndarray
    sigma_pos_m: float  # 1-sigma along the worst horizontal axis
    health: str  # "ok" | "degraded" | "lost"
    health_reasons: tuple[str, ...]


def _inverse(s: np.ndarray) -> np.ndarray | None:
    """Inverse of a symmetric positive definite innovation covariance (None if it is not).

    Closed forms for the 1- and 2-dimensional measurements used here.
    """
    if s.shape == (1, 1):
        return 1.0 / s if s[0, 0] > 0.0 else None
    if s.shape == (2, 2):
        a, b, d = s[0, 0], 0.5 * (s[0, 1] + s[1, 0]), s[1, 1]
        det = a * d - b * b
        if not (a > 0.0 and det > 0.0):
            return None
        return np.array([[d, -b], [-b, a]]) / det
    try:
        np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        return None
    return np.linalg.inv(s)


def _gain_terms(p: np.ndarray, h, r):
    """(P h', S^-1) of an update: matrices for a matrix `h`; for a tuple of state indices
    (a scalar measurement of their sum) P h' as a vector and S^-1 as a float (None: S is not
    positive definite)."""
    if isinstance(h, tuple):
        pht = p[:, h[0]] if len(h) == 1 else p[:, list(h)].sum(axis=1)
        s = sum(float(pht[i]) for i in h) + r
        return pht, (1.0 / s if s > 0.0 else None)
    pht = p @ h.T
    return pht, _inverse(h @ pht + r)


class _BoatEKF(ExtendedKalmanFilter):
    """filterpy's EKF (state, covariance, predict) with the boat's nonlinear transition.

    `predict_x` is overridden to propagate the nonlinear model and set F, its Jacobian, which
    filterpy's `predict` then uses for P = F P F' + Q. Updates: see `PoseFilter._apply`.
    """

    def __init__(self, noise: ProcessNoise) -> None:
        super().__init__(dim_x=DIM, dim_z=2)
        self.noise = noise
        self.dt = 0.0
        # the levelled (forward, starboard) acceleration, held as input until the next sample
        self.accel: tuple[float, float] | None = None

    def predict_x(self, u=0) -> None:
        self.x, self.F = transition(self.x, self.dt, self.noise, self.accel)


class PoseFilter:
    """The boat's pose filter; feed it `GpsFix` / `Imu` / `Heading` / `Propulsion` in time order."""

    def __init__(
        self,
        frame: LocalFrame,
        config: FilterConfig | None = None,
        initial: InitialGuess | None = None,
    ) -> None:
        self.frame = frame
        self.config = cfg = config or FilterConfig()
        # Q = this * dt, without and with an accelerometer driving the speed
        self._process = cfg.process  # its GPS error model follows what `_gps_noise` measures
        self._v_mean = 0.0  # the sideways velocity, averaged over the GPS velocities
        self._dark: tuple[float, ProcessNoise] | None = None  # (since, model) without them
        self._q_plain = np.diag(cfg.process.densities(accelerometer=False))
        self._q_imu = np.diag(cfg.process.densities(accelerometer=True))
        self._gps_noise = GpsNoise()
        self._ekf = _BoatEKF(cfg.process)
        self._ekf.x = np.zeros(DIM)
        self._prior = PRIOR_SIGMA.copy()
        self._prior[[GE, GN]] = cfg.process.gps_error_sigma
        self._prior[LW] = cfg.process.idle_sigma
        self._ekf.P = np.diag(self._prior**2)
        self._time: float | None = None
        self._anchored = False
        self._previous_fix: tuple[float, float, float, float] | None = None
        self._last: dict[str, float] = {}
        self._last_accepted: dict[str, float] = {}
        self._time_faults: Counter[str] = Counter()
        self._counts: Counter[tuple[str, str]] = Counter()
        self._attitude = (0.0, 0.0)  # the latest roll and pitch (level until one comes)
        self._accel_until = -math.inf  # the held accelerometer reading is stale after this
        self.driving: bool | None = None  # the autopilot's latest Propulsion (None: unknown)
        self._throttle_now: float | None = None  # its latest throttle (None: none yet)
        self._stopped: bool | None = None  # what the hull coasts to: motors stopped, or idle
        self._coasting = Coasting(cfg.stop_tau_s, cfg.stopped_speed_sigma)
        self._vel_excess = InnovationExcess(cfg.vel_excess_s)  # what the model cannot follow
        self._throttle_speed = ThrottleSpeed(
            cfg.throttle_lag_s, cfg.process.speed_smooth_s, cfg.min_throttle,
            cfg.min_low_throttle, cfg.low_settle_s,
        )
        self._throttle_excess = InnovationExcess(cfg.throttle_excess_s, dims=1)
        gate = {"probability": cfg.gate_probability, "reanchor_after": cfg.reanchor_after}
        self._gates = {
            "gps": Gate(2, **gate),
            "gps_vel": Gate(2, **gate),
            "imu": Gate(1, **gate),
            "heading": Gate(1, **gate),
            "propulsion": Gate(1, **gate),
            "throttle": Gate(1, **gate),
            "sway": Gate(1, **gate),
        }
        self._turn_from: tuple[float, float] | None = None  # (t, heading) a turn is measured from
        if initial is not None:
            self._start(initial)

    def _start(self, g: InitialGuess) -> None:
        values = (g.t, g.x, g.y, g.heading, g.speed, g.sigma_pos_m)
        sigmas = (g.sigma_pos_m, g.sigma_heading_rad, g.sigma_speed)
        if not all(math.isfinite(v) for v in values + sigmas) or min(sigmas) <= 0:
            raise ValueError(f"initial guess must be finite with positive sigmas: {g}")
        self._ekf.x[[X, Y, PSI, S]] = g.x, g.y, math.remainder(g.heading, 2 * math.pi), g.speed
        p = self._prior**2
        p[[X, Y, PSI, S]] = np.square(
            (g.sigma_pos_m, g.sigma_pos_m, g.sigma_heading_rad, g.sigma_speed)
        )
        self._ekf.P = np.diag(p)
        self._time = g.t
        self._anchored = True

    # --- public state ----------------------------------------------------------------------
    @property
    def time(self) -> float | None:
        """The filter's time: that of the newest message it has used (None before any)."""
        return self._time

    @property
    def anchored(self) -> bool:
        """True once a position is known (first GPS fix or an initial guess)."""
        return self._anchored

    def counts(self) -> dict[str, dict[str, int]]:
        """Verdicts so far: {kind: {reason: n}}; accepted reasons are 'ok', 'init', 'reanchor'."""
        out: dict[str, dict[str, int]] = {}
        for (kind, reason), n in sorted(self._counts.items()):
            out.setdefault(kind, {})[reason] = n
        return out

    # --- time ------------------------------------------------------------------------------
    def _q(self, accel: float | tuple[float, float] | None) -> np.ndarray:
        """Q per second, with or without an accelerometer driving the speed."""
        return self._q_plain if accel is None else self._q_imu

    def predict_to(self, t: float) -> None:
        """Advance the state to time `t` (never backwards) in sub-steps of <= max_step_s."""
        if not math.isfinite(t):
            raise ValueError(f"predict_to: time must be finite, got {t}")
        if self._time is None:
            self._time = t
            return
        dt = t - self._time
        if dt < 0:
            raise ValueError(f"predict_to: {t} is before the filter's time {self._time}")
        ekf = self._ekf
        ekf.noise = self._motion(self._time)
        for span, accel in self._spans(self._time, t):
            n = max(1, math.ceil(span / self.config.max_step_s - 1e-9))
            ekf.accel = accel
            ekf.dt, ekf.Q = span / n, self._q(accel) * (span / n)
            for _ in range(n):
                ekf.predict()
        self._time = t

    def _motion(self, t: float | None) -> ProcessNoise:
        """The motion model at `t`. With GPS velocity, the sideways velocity keeps what the
        accelerometer says (`process.sway_tau`: the waves' sway passes undistorted, the bias
        is the bl state). Without it for `degraded_after_s`, bl drifts with the attitude's
        error, whose double integral (20 m in a 30 s outage) would outgrow what a hull's
        damped sway can do: the sideways velocity then relaxes over `dark_sway_tau_s` to
        its mean while GPS last saw it (the leeway the current state has not taken up)."""
        last = self._last_accepted.get("gps_vel", -math.inf)
        if t is not None and t - last <= self.config.degraded_after_s:
            return self._process
        if self._dark is None or self._dark[0] != last:
            tau = self.config.dark_sway_tau_s
            self._dark = last, replace(self._process, sway_tau=tau, sway_rest=self._v_mean)
        return self._dark[1]

    def _spans(self, t0: float, t1: float) -> list[tuple[float, tuple[float, float] | None]]:
        """The steps (seconds, accelerometer input) from `t0` to `t1`: the held reading
        until it goes stale, then none. Holding the last reading across a link gap made a
        boat at rest 'accelerate' to 16 m/s in a 100 s gap (the e2e link-cut test)."""
        accel, until = self._ekf.accel, self._accel_until
        if accel is None or t1 <= until:
            spans = [(t1 - t0, accel)]
        else:
            spans = [(max(until - t0, 0.0), accel), (t1 - max(until, t0), None)]
        return [(dt, a) for dt, a in spans if dt > 0]

    def _time_fault(self, kind: str, t: float) -> str | None:
        """Why `t` cannot be used for a message of `kind` now, or None; "clock_reset" when
        `reanchor_after` time faults of this kind in a row say its clock has restarted."""
        last = self._last.get(kind)
        if last is not None and t == last:
            return "duplicate"
        reason = None
        if last is not None and t < last:
            reason = "time_backwards"
        elif self._time is not None and t < self._time:
            return "stale"
        elif self._time is not None and t - self._time > self.config.max_gap_s:
            reason = "time_jump"
        if reason is None:
            self._time_faults[kind] = 0
            return None
        self._time_faults[kind] += 1
        return reason if self._time_faults[kind] < self.config.reanchor_after else "clock_reset"

    def _restart_clock(self, t: float) -> None:
        """The sources' clock jumped for good: continue from `t`, unsure of where we are."""
        self._time = t
        self._last.clear()
        self._last_accepted.clear()
        self._time_faults.clear()
        p = self._ekf.P
        for i in (X, Y, S, CE, CN):
            p[i, i] += self._prior[i] ** 2
        self._counts[("clock", "clock_reset")] += 1

    # --- updates ---------------------------------------------------------------------------
    def update(self, m: Measurement) -> Verdict:
        """Use one measurement (after predicting to its time); say whether it was accepted."""
        kind = _KINDS.get(type(m))
        if kind is None:
            raise TypeError(
                "PoseFilter.update takes GpsFix, Imu, Heading, Propulsion or Throttle, not"
                f" {type(m)}"
            )
        if not (type(m.t) is float or isinstance(m.t, numbers.Real)) or not math.isfinite(m.t):
            return self._verdict(kind, "not_finite")
        cfg = self.config
        enu = None
        if kind == "gps":
            reason = checks.check_gps(m, cfg.min_fix_type)
            if reason is None:
                enu = self.frame.to_enu(m.lat, m.lon)
                reason = self._gps_position_fault(*enu)
        elif kind == "imu":
            reason = checks.check_imu(m, cfg.max_gyro_rate_rad_s, cfg.max_accel_m_s2)
        elif kind == "heading":
            reason = checks.check_heading(m)
        elif kind == "propulsion":
            reason = checks.check_propulsion(m)
        else:
            reason = checks.check_throttle(m)
        if reason is not None:
            return self._verdict(kind, reason)
        reason = self._time_fault(kind, m.t)
        event = None
        if reason == "clock_reset":
            self._restart_clock(m.t)
            event = reason
        elif reason is not None:
            return self._verdict(kind, reason)
        self.predict_to(m.t)
        self._last[kind] = m.t
        if kind == "gps":
            verdict = self._update_gps(m, *enu)
        elif kind == "imu":
            verdict = self._apply("imu", m.rate_rad_s, _H_GYRO, cfg.gyro_sigma_rad_s**2)
            if m.accel is not None:  # the speed follows it until the next sample
                self._ekf.accel = self._level(m.accel)
                self._accel_until = m.t + cfg.accel_hold_s
        elif kind == "heading":
            if m.roll_rad is not None and m.pitch_rad is not None:
                self._attitude = (m.roll_rad, m.pitch_rad)
            sigma = max(m.sigma_rad, cfg.min_heading_sigma_rad)
            verdict = self._apply("heading", m.heading_rad, _H_HEADING, sigma**2)
            self._turned()
        elif kind == "propulsion":
            verdict = self._propulsion(m)
        else:
            verdict = self._throttle(m)
        if event is not None:
            verdict = replace(verdict, event=event)
        return verdict

    def _turned(self) -> None:
        """After a turn of `turn_rad` within `turn_s`, with GPS velocity, the sideways velocity
        through the water is about 0.

        Turning, the ground velocity rotates with the heading but the current does not: the
        turn tells the speed through the water from the current, but only if the boat is
        known not to slide sideways through the water (the accelerometer alone cannot say:
        a wrong speed leaves a sideways velocity that keeps the ground velocity right). On a
        straight leg the same constraint, taken from the yaw's small wobble, misleads: what
        the waves leave of the sway is steered against and so follows the heading (taken at
        every 0.25 rad of the windy transit's wobble, its stopped outage ended 24 m off)."""
        cfg, psi, t = self.config, float(self._ekf.x[PSI]), self._time
        start = self._turn_from
        dark = self._motion(t) is not self._process  # in an outage v relaxes instead
        if start is None or dark or t - start[0] > cfg.turn_s:
            self._turn_from = t, psi
        elif abs(math.remainder(psi - start[1], 2.0 * math.pi)) >= cfg.turn_rad:
            self._turn_from = t, psi
            self._apply("sway", 0.0, _H_SWAY, cfg.sway_sigma_m_s**2)

    def _propulsion(self, m: Propulsion) -> Verdict:
        """The motors' state; stopped, the hull coasts to rest (`_unpowered`)."""
        self.driving = m.driving
        return self._unpowered(m.t, m.driving and self._thrust())

    def _thrust(self) -> bool:
        """Does the hull have thrust: the latest throttle or the one it feels on average
        (throttle.py) from `min_low_throttle` on? Yes before any throttle reading. Either
        alone misleads: the average lags a throttle opened (at 100% the hull makes 0.7 m/s
        within 1 s), the latest flickers with a station-keeping controller (0-6%)."""
        if self._throttle_now is None:
            return True
        low = self.config.min_low_throttle
        return abs(self._throttle_now) >= low or abs(self._throttle_speed.thrust) >= low

    def _unpowered(self, t: float, powered: bool) -> Verdict:
        """Without thrust the speed through the water is, within the coasting bound
        (coasting.py), 0 with the motors stopped and lw at next to no throttle (0 = s - lw:
        with GPS, what teaches lw). Applied only while the filter is less sure than that
        bound, so repeating it at every heartbeat and throttle reading does not make it
        overconfident; not before a first fix (the state is then only the prior)."""
        stopped = not self.driving
        if stopped != self._stopped:  # coasting to another speed
            self._stopped = stopped
            self._coasting.restart()
        h = (_H_STOPPED if stopped else _H_IDLE)[0]
        x, p = self._ekf.x, self._ekf.P
        sigma = self._coasting.bound(t, powered, float(h @ x))
        if sigma is None or not self._anchored or float(h @ p @ h) <= sigma**2:
            return self._verdict("propulsion", "ok")
        return self._apply("propulsion", np.zeros(1), h[None, :], np.array([[sigma**2]]))

    def _throttle(self, m: Throttle) -> Verdict:
        """The throttle while driving: the speed through the water is k sqrt(throttle) at
        cruise, kl sqrt(throttle) creeping ahead below it, -kr sqrt(-throttle) astern, each
        gain learned (throttle.py), speed and throttle smoothed alike. Not used ("idle") when
        stopped, near rest, braking or before the motors' state is known; near zero while
        driving, the hull has no thrust (`_unpowered`)."""
        self._throttle_now = float(m.fraction)
        regime = self._throttle_speed.feature(m.t, float(m.fraction))
        if self.driving:
            self._unpowered(m.t, self._thrust())
        if regime is None or not self.driving:
            return self._verdict("throttle", "idle")
        x, p = self._ekf.x, self._ekf.P
        f, name = regime
        # below cruise the relation holds going the throttle's way: astern while going ahead
        # is braking (Rover slows so for a pivot), ahead while going astern likewise
        if name != "cruise" and f * x[SL] <= 0.0:
            return self._verdict("throttle", "idle")
        g = _GAINS[name]
        h = np.zeros((1, DIM))
        h[0, SL], h[0, g] = 1.0, -f  # 0 = sl - k f, both smoothed alike
        y = float(x[SL] - x[g] * f)
        hph = p[SL, SL] - 2.0 * f * p[SL, g] + f * f * p[g, g]
        base = self.config.throttle_speed_sigma**2
        r = self._throttle_excess.update(m.t, y * y, hph, base)
        return self._apply("throttle", np.zeros(1), h, np.array([[r]]))

    def _level(self, accel: tuple[float, float, float]) -> tuple[float, float]:
        """The boat's (forward, starboard) acceleration (m/s^2) from the body-frame specific
        force: the reading rotated by the latest roll and pitch into the level,
        heading-aligned frame, so gravity leaks in only by the attitude's error (a boat
        pitching 5 degrees in waves would otherwise read 0.85 m/s^2 of surge)."""
        fx, fy, fz = accel
        roll, pitch = self._attitude
        sr, cr, sp = math.sin(roll), math.cos(roll), math.sin(pitch)
        return math.cos(pitch) * fx + sp * (sr * fy + cr * fz), cr * fy - sr * fz

    def _gps_position_fault(self, x: float, y: float) -> str | None:
        """A fix too far from the datum, or from where we are, to be believable at all."""
        cfg, ekf = self.config, self._ekf
        if math.hypot(x, y) > cfg.max_range_m:
            return "out_of_area"
        if self._anchored:
            spread = math.sqrt(ekf.P[X, X] + ekf.P[Y, Y])
            if math.hypot(x - ekf.x[X], y - ekf.x[Y]) > cfg.max_jump_m + 6.0 * spread:
                return "far_jump"
        return None

    def _set_gps_error(self, sigma: float, tau: float) -> None:
        """Use a slow GPS error of `sigma` m per axis and correlation time `tau` s from now on.

        A change of the error believed is also a change of what the filter took from the
        fixes before (Schmidt's consider state): the position came from fixes that carried
        it, so the change of variance goes on both the error state and, mirrored, the
        position (P += g d d', d = GPS error - position), which leaves the fixes' own sum
        x + ge as certain as before and the position as uncertain as the GPS error. A smaller
        error takes out what P holds along d, no more (P stays positive definite)."""
        old = self._process
        if sigma == old.gps_error_sigma and tau == old.gps_error_tau:
            return
        change = sigma**2 - old.gps_error_sigma**2
        p = self._ekf.P
        for pos, err in ((X, GE), (Y, GN)):  # g d d', d = e_err - e_pos
            d = np.zeros(DIM)
            d[err], d[pos] = 1.0, -1.0
            step = change
            if step < 0.0:
                held = 1.0 / float(d @ np.linalg.solve(p, d))  # P's variance along d
                step = max(step, -SHRINK_LIMIT * held)
            p += step * np.outer(d, d)
        self._process = replace(old, gps_error_sigma=sigma, gps_error_tau=tau)
        self._dark = None
        self._ekf.noise = self._motion(self._time)
        q = 2.0 * sigma**2 / tau
        for m in (self._q_plain, self._q_imu):
            m[GE, GE] = m[GN, GN] = q

    def _lagged(self) -> tuple[np.ndarray, np.ndarray]:
        """The state `gps_lag_s` ago (what the receiver measured) and its Jacobian."""
        ekf = self._ekf
        return transition(ekf.x, -self.config.gps_lag_s, ekf.noise, ekf.accel)

    def _update_gps(self, fix: GpsFix, x: float, y: float) -> Verdict:
        cfg, ekf = self.config, self._ekf
        sigma = max(
            fix.h_acc_m if fix.h_acc_m is not None else cfg.default_h_acc_m, cfg.min_h_acc_m
        )
        if fix.fix_type == FIX_2D:
            sigma *= cfg.fix_2d_factor
        # the receiver's claim, calibrated by what its fixes show (white noise in R, the slow
        # error as the ge/gn states)
        self._gps_noise.add(fix.t, x, y, fix.vel_e, fix.vel_n, sigma**2)
        noise = self._gps_noise.model()
        white = max((noise.white if noise.white is not None else 1.0) * sigma**2,
                    cfg.min_h_acc_m**2)  # fmt: skip
        self._set_gps_error(*self._slow_error(noise, sigma**2, fix.h_acc_m is not None))
        r_pos = np.eye(2) * white
        here = (fix.t, x, y, sigma**2)
        if self._anchored:
            then, f = self._lagged()
            position = self._apply(
                "gps",
                np.array([x, y]),
                _H_POS @ f,
                r_pos,
                hx=_H_POS @ then,
                confirm=lambda: self._agrees(here),
            )
        elif self._agrees(here):
            # two fixes that agree: take the position as it is, with the receiver's accuracy
            # and its slow error, which the fix carries (the position's error mirrors it)
            ekf.x[X], ekf.x[Y] = x, y
            ekf.P[[X, Y], :] = 0.0
            ekf.P[:, [X, Y]] = 0.0
            for pos, err in ((X, GE), (Y, GN)):
                ekf.P[pos, pos] = white + ekf.P[err, err]
                ekf.P[pos, err] = ekf.P[err, pos] = -ekf.P[err, err]
            self._anchored = True
            self._last_accepted["gps"] = fix.t
            position = self._verdict("gps", "init", event="init")
        else:
            position = self._verdict("gps", "init_wait")
        # a fix not taken is what the next one must agree with to anchor or re-anchor
        self._previous_fix = None if position.accepted else here
        if fix.vel_n is None:
            return position
        if fix.vel_acc is not None:
            v_sigma = max(fix.vel_acc, cfg.min_vel_acc)
        elif noise.vel_var is not None:
            v_sigma = max(math.sqrt(noise.vel_var), cfg.min_vel_sigma_measured)
        else:
            v_sigma = cfg.default_vel_acc
        velocity = self._update_velocity(fix.t, np.array([fix.vel_e, fix.vel_n]), v_sigma)
        return Verdict(
            position.accepted, "gps", position.reason, position.nis, velocity, position.event
        )

    def _slow_error(self, noise: NoiseModel, ref_var: float, claimed: bool) -> tuple[float, float]:
        """The slow GPS error model (sigma m per axis, tau s): the posterior of the one the
        fixes may carry (gps_noise.py), or the prior `process.gps_error_sigma` while they
        cannot tell yet; plus, from a receiver that reported an accuracy (`claimed`), the part
        of its claim that the fixes show as neither white noise nor slow error."""
        if noise.slow is None or noise.tau_s is None:
            return self.config.process.gps_error_sigma, self.config.process.gps_error_tau
        slow = noise.slow + (noise.unshown or 0.0) * claimed
        return max(math.sqrt(slow * ref_var), self.config.min_slow_gps_error_m), noise.tau_s

    def _agrees(self, fix: tuple[float, float, float, float]) -> bool:
        """Does this fix (t, x, y, variance) agree with the previous one not taken?

        Anchoring (and re-anchoring) on one fix would trust a multipath jump; two consecutive
        fixes that agree within their noise and the distance the boat can cover are trusted.
        """
        prev = self._previous_fix
        if prev is None:
            return False
        (t0, x0, y0, var0), (t1, x1, y1, var1) = prev, fix
        spread = var0 + var1 + (self.config.max_speed_m_s * (t1 - t0)) ** 2
        limit = chi2_threshold(2, self.config.gate_probability)
        return ((x1 - x0) ** 2 + (y1 - y0) ** 2) / spread <= limit

    def _update_velocity(self, t: float, z: np.ndarray, sigma: float) -> Verdict:
        """The fix's velocity, with R = the receiver's noise plus what the model cannot
        follow (waves, sway: matching.py), so those velocities are weighed, not gated out."""
        st, f = self._lagged()
        sn, cs, s, v = math.sin(st[PSI]), math.cos(st[PSI]), st[S], st[V]
        h = np.zeros((2, DIM))
        # v_e = s sin psi + v cos psi + ce, v_n = s cos psi - v sin psi + cn
        h[0, PSI], h[0, S], h[0, V], h[0, CE] = s * cs - v * sn, sn, cs, 1.0
        h[1, PSI], h[1, S], h[1, V], h[1, CN] = -s * sn - v * cs, cs, -sn, 1.0
        h = h @ f
        hx = np.array(ground_velocity(st))
        y = z - hx
        hph = float(np.einsum("ij,jk,ik->", h, self._ekf.P, h))  # trace of H P H'
        var = self._vel_excess.update(t, float(y @ y), hph, sigma**2)
        last = self._last_accepted.get("gps_vel")
        verdict = self._apply("gps_vel", z, h, np.eye(2) * var, hx=hx)
        if verdict.accepted:  # over the last sway_mean_s: the waves' part averages out
            step = 1.0 if last is None else min(1.0, (t - last) / self.config.sway_mean_s)
            self._v_mean += step * (float(self._ekf.x[V]) - self._v_mean)
        return verdict

    def _apply(
        self,
        kind: str,
        z: np.ndarray | float,
        h: np.ndarray | tuple[int, ...],
        r: np.ndarray | float,
        hx: np.ndarray | None = None,
        confirm: Callable[[], bool] | None = None,
    ) -> Verdict:
        """Gate and apply one EKF update z = h(x) + v, v ~ N(0, R), with Jacobian `h`.

        `h` is a matrix, or, for a scalar measurement of the sum of some states (the gyro:
        r + b; the heading; the speed), the tuple of their indices, with `z` and `r` floats:
        P h' is then a sum of P's columns and S a float, without matrix products (the IMU's
        50 Hz update is most of the filter's inputs). `hx` is h(x) (default: the linear
        h @ x). `confirm`, if given, must also agree before a re-anchor happens. The update is
        written out here rather than calling filterpy's `ExtendedKalmanFilter.update`: the
        gate needs S = H P H' + R first and the update reuses it and its closed-form inverse,
        where filterpy would compute S again, invert it with scipy and deep-copy z (measured:
        ~3x the cost of the whole update).
        """
        ekf = self._ekf
        x, p = ekf.x, ekf.P
        scalar = isinstance(h, tuple)
        if scalar:
            y = z - sum(float(x[i]) for i in h)
            if kind == "heading":
                y = math.remainder(y, 2.0 * math.pi)
        else:
            y = z - (h @ x if hx is None else hx)
        pht, s_inv = _gain_terms(p, h, r)
        if s_inv is None:
            value = math.inf
        elif scalar:
            value = y * y * s_inv
        else:
            value = float(y @ s_inv @ y)
        if not (math.isfinite(value) and value >= 0.0):
            return self._verdict(kind, "numerical")
        gate = self._gates[kind]
        outcome = gate.check(value)
        if outcome == "reanchor" and confirm is not None and not confirm():
            outcome = "gate"
            gate.consecutive_rejections = gate.reanchor_after - 1  # next one that agrees
        if outcome == "gate":
            return self._verdict(kind, "gate", value)
        if outcome == "reanchor":
            idx = list(_ANCHORS[kind])
            p = p.copy()
            p[idx, :] = 0.0
            p[:, idx] = 0.0
            p[idx, idx] = self._prior[idx] ** 2
            pht, s_inv = _gain_terms(p, h, r)
            if s_inv is None:
                return self._verdict(kind, "numerical", value)
        if scalar:
            # one dimension, optimal gain: Joseph's form reduces to P - P h' h P / S, and
            # the outer product of a vector with itself is exactly symmetric; P is finite,
            # so the new state and covariance are finite when the gain's scalars are
            step = s_inv * y
            if not math.isfinite(step):
                return self._verdict(kind, "numerical", value)
            x_new = x + pht * step
            p_new = p - pht[:, None] * (pht * s_inv)
        else:
            k = pht @ s_inv
            x_new = x + k @ y
            i_kh = _EYE - k @ h
            p_new = i_kh @ p @ i_kh.T + k @ r @ k.T  # Joseph form: stays PSD
            # and symmetric: rounding's asymmetric part would otherwise grow fix by fix
            p_new = 0.5 * (p_new + p_new.T)
            if not (np.isfinite(x_new).all() and np.isfinite(p_new).all()):
                return self._verdict(kind, "numerical", value)
        x_new[PSI] = math.remainder(x_new[PSI], 2.0 * math.pi)
        ekf.x, ekf.P = x_new, p_new
        self._last_accepted[kind] = self._time
        event = "reanchor" if outcome == "reanchor" else None
        return self._verdict(kind, outcome, value, event=event)

    def _verdict(
        self, kind: str, reason: str, value: float | None = None, event: str | None = None
    ) -> Verdict:
        self._counts[(kind, reason)] += 1
        return Verdict(reason in ACCEPTED, kind, reason, value, event=event)

    # --- output ----------------------------------------------------------------------------
    def estimate(self, t: float | None = None) -> Estimate:
        """The pose at the filter's time, or extrapolated to a later `t` (state unchanged)."""
        st, p = self._ekf.x.copy(), self._ekf.P.copy()
        t_now = self._time if self._time is not None else (t if t is not None else 0.0)
        if t is not None and self._time is not None:
            if not math.isfinite(t) or t < self._time:
                raise ValueError(f"estimate: t={t} is not finite or before the filter's time")
            noise = self._motion(self._time)
            for span, accel in self._spans(self._time, t):
                n = max(1, math.ceil(span / self.config.max_step_s - 1e-9))
                q = self._q(accel) * (span / n)
                for _ in range(n):
                    st, f = transition(st, span / n, noise, accel)
                    p = f @ p @ f.T + q
            t_now = t
        a, b, d = p[X, X], p[X, Y], p[Y, Y]  # largest eigenvalue of the 2x2 position block
        sigma_pos = math.sqrt(max(0.5 * (a + d) + math.hypot(0.5 * (a - d), b), 0.0))
        health, reasons = self._health(t_now, sigma_pos, p)
        ve, vn = ground_velocity(st)
        if self._anchored:
            lat, lon = self.frame.to_geodetic(st[X], st[Y])
            x, y = float(st[X]), float(st[Y])
        else:
            lat = lon = x = y = math.nan
        return Estimate(
            t=t_now,
            lat=lat,
            lon=lon,
            x=x,
            y=y,
            heading=float(st[PSI]),
            speed=math.hypot(ve, vn),
            course=math.atan2(ve, vn),
            vel_e=ve,
            vel_n=vn,
            yaw_rate=float(st[R]),
            gyro_bias=float(st[B]),
            current=(float(st[CE]), float(st[CN])),
            state=st,
            covariance=p,
            sigma_pos_m=sigma_pos,
            health=health,
            health_reasons=reasons,
        )

    def _health(self, t: float, sigma_pos: float, p: np.ndarray) -> tuple[str, tuple[str, ...]]:
        cfg = self.config
        lost: list[str] = []
        degraded: list[str] = []
        if not self._anchored:
            lost.append("no GPS fix yet")
        elif sigma_pos > cfg.lost_sigma_m:
            lost.append(f"position sigma {sigma_pos:.1f} m")
        elif sigma_pos > cfg.degraded_sigma_m:
            degraded.append(f"position sigma {sigma_pos:.1f} m")
        for kind, what, limit in (
            ("gps", "GPS position", cfg.degraded_after_s),
            ("heading", "heading", cfg.degraded_after_s),
            ("imu", "IMU", 1.0),
        ):
            last = self._last_accepted.get(kind)
            if last is None:
                degraded.append(f"no {what} accepted yet")
            elif t - last > limit:
                degraded.append(f"no {what} accepted for {t - last:.1f} s")
        if math.sqrt(p[PSI, PSI]) > math.radians(10.0):
            degraded.append(f"heading sigma {math.degrees(math.sqrt(p[PSI, PSI])):.0f} deg")
        if lost:
            return "lost", tuple(lost + degraded)
        return ("degraded" if degraded else "ok"), tuple(degraded)

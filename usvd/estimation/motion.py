"""The boat's motion model: state layout, transition with its Jacobian, process noise.

State (local ENU metres of a `LocalFrame`, headings clockwise from north):

    x, y      position east, north (m)
    psi       heading (rad)
    s         speed through the water along the heading (m/s)
    r         yaw rate (rad/s, positive to starboard)
    b         gyro z bias (rad/s): the gyro reads r + b
    ce, cn    drift over ground not along the heading: water current and leeway (m/s)
    ge, gn    the GPS receiver's slowly varying position error (m): atmosphere, multipath
    ba        forward accelerometer bias (m/s^2): the levelled accelerometer reads ds/dt + ba
    v         velocity to starboard over the water's slow drift (m/s): sway, waves' orbital motion
    bl        starboard accelerometer bias (m/s^2): the levelled accelerometer reads
              dv/dt + s r + bl (the sensor's bias and gravity leaking in through the roll's
              levelling error)
    k         the hull's speed through the water per square root of throttle (m/s), learned
              from the boat's own GPS while it drives (`usvd.estimation.throttle`)
    sl        the speed s smoothed over `speed_smooth_s`: what the smoothed throttle is
              compared with, so the waves' part of both is averaged out of the comparison
    kr        the same gain going astern (reverse throttle): another relation, since a
              propeller pushes less in reverse and the wind along the heading weighs more
              at the low speeds a boat reverses at to hold a station
    kl        the same gain ahead below `FilterConfig.min_throttle`: a boat holding a
              station bow into the current creeps ahead at a few percent, where the hull's
              linear drag and the wind make it another relation than at cruise
    lw        the speed through the water along the heading that the hull settles at with next
              to no throttle (m/s): holding a station bow into the current at 0-6%, the wind's
              push and that little thrust; learned from the boat's own GPS there, and what the
              speed relaxes to there in an outage (`usvd.estimation.coasting`)

A boat's velocity over ground is its speed along the heading, its sideways motion and the
current,
    u = s (sin psi, cos psi) + v (cos psi, -sin psi) + (ce, cn),
so it crabs in a cross current and can hold station pointing into one (s = |c|, u = 0), which
a constant-course model cannot describe. With an accelerometer (levelled: the forward and
starboard accelerations a, l of the boat) the motion follows it, strapdown:
    ds/dt = a - ba + v r        dv/dt = l - bl - s r - v / tau_v
so the IMU sees the boat slow down when the throttle is cut, which no random walk can, and
sees the hull swing with the waves, which a slowly varying current cannot follow. Both
accelerometer axes have a bias state: the sensor's and the attitude's levelling error (0.3
degrees of roll is 0.05 m/s^2). With GPS velocity the sideways channel forgets nothing
(tau_v infinite): it was once high-passed at 2 s instead of modelling bl, to keep an
unmodelled bias bounded (bias x tau_v); but a high-pass at the waves' periods lags and
shrinks the waves' sideways velocity, and the GPS velocity innovations that leaves, rotated
by the yaw's wobble, were taken as the split between the speed through the water and the
current along the heading: on the windy transit the speed ran 1 m/s low and the current
1 m/s high in 400 s, with the filter growing surer of both (full NEES 24-26; 17 without
waves; the slide shrank as tau_v grew: 30 s, 100 s, 1e4 s). That the boat does not slide
sideways through the water is then said only after a turn (filter.py `_turned`), and in a
GPS outage v relaxes within seconds to its mean (`ProcessNoise.sway_rest`), as a damped
hull's sway does, so bl's drift does not double-integrate into the position.
Without an accelerometer the speed is a random walk (the throttle) and v stays 0. The yaw rate
is a random walk (the rudder), the biases slow random walks, the current and the GPS error
Gauss-Markov processes. Modelling the GPS error as a state (rather than as white noise) is
what keeps the reported position covariance honest: errors correlated over tens of seconds or
minutes cannot be averaged away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

X, Y, PSI, S, R, B, CE, CN, GE, GN, BA, V, BL, K, SL, KR, KL, LW = range(18)
STATE_NAMES = (
    "x", "y", "psi", "s", "r", "b", "ce", "cn", "ge", "gn", "ba", "v", "bl", "k", "sl", "kr",
    "kl", "lw",
)
# the states before K are the boat's and its sensors'; K, SL, KR, KL the throttle's relations
# and LW the idle hull's (model parameters, with no truth to score them against)
PHYSICAL = K
DIM = len(STATE_NAMES)
_EYE = np.eye(DIM)


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous-time noise densities (variance per second) and the Gauss-Markov processes."""

    pos: float = 0.01  # m^2/s: waves, unmodelled sway
    heading: float = 1e-6  # rad^2/s
    speed: float = 0.01  # (m/s)^2/s without an accelerometer: throttle changes, ~0.1 m/s^2
    speed_imu: float = 0.002  # (m/s)^2/s driven by the accelerometer: its noise, sway, waves
    # (rad/s)^2/s: the rudder. Rover pivots into a new leg at 2-5 rad/s^2 for a few tenths of
    # a second (ArduPilot SITL); 0.01 (a 0.1 rad/s^2 walk) gated the gyro out ten times in a
    # row at each pivot and re-anchored the IMU. 1.0 takes a 5 rad/s^2 step between IMU
    # samples down to 6 Hz within two sigma; the gyro measures the rate every sample anyway
    yaw_rate: float = 1.0
    gyro_bias: float = 1e-8  # (rad/s)^2/s: bias random walk 1e-4 rad/s/sqrt(s)
    # (m/s^2)^2/s: the bias and the attitude's levelling error (0.3 deg, changing over ~20 s,
    # is g x 0.005 = 0.05 m/s^2), a walk of 0.016 m/s^2/sqrt(s)
    accel_bias: float = 2.5e-4
    sway_tau: float = math.inf  # s: the sideways velocity's memory (none: bl is a state)
    sway_rest: float = 0.0  # m/s: what the sideways velocity relaxes to over sway_tau
    current_sigma: float = 0.5  # m/s, stationary std of the current
    current_tau: float = 600.0  # s
    # the slow GPS error assumed until the receiver's fixes show what it is (gps_noise.py)
    gps_error_sigma: float = 0.7  # m per axis, stationary std
    gps_error_tau: float = 60.0  # s
    # (m/s)^2/s: the throttle-to-speed gain drifts slowly (load, fouling, battery voltage)
    throttle_gain: float = 1e-7
    speed_smooth_s: float = 4.0  # s: the smoothing of sl (and of the throttle it is compared to)
    # the idle hull's speed: the wind's push (a few percent of a breeze: the simulator's 1.5 m
    # catamaran drifts at 0.1-0.4 m/s in 2-4 m/s of wind) and a little thrust, changing as the
    # wind does
    idle_sigma: float = 0.3  # m/s, stationary std
    idle_tau: float = 600.0  # s

    def densities(self, accelerometer: bool = False) -> np.ndarray:
        """The diagonal of Q per second; `accelerometer`: the speed follows the IMU."""
        q_current = 2.0 * self.current_sigma**2 / self.current_tau
        q_gps = 2.0 * self.gps_error_sigma**2 / self.gps_error_tau
        q_idle = 2.0 * self.idle_sigma**2 / self.idle_tau
        speed = self.speed_imu if accelerometer else self.speed
        bias = self.accel_bias if accelerometer else 0.0
        sway = self.speed_imu if accelerometer else 0.0
        return np.array(
            [self.pos, self.pos, self.heading, speed, self.yaw_rate, self.gyro_bias]
            + [q_current, q_current, q_gps, q_gps, bias, sway, bias, self.throttle_gain, 0.0]
            + [self.throttle_gain, self.throttle_gain, q_idle]
        )


def transition(
    x: np.ndarray,
    dt: float,
    noise: ProcessNoise,
    accel: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate the state by `dt` seconds (negative: back in time); return (state, Jacobian F).

    `accel` is the levelled (forward, starboard) accelerometer reading (m/s^2) held over the
    step, or None when there is none (the speed then stays as it is, up to the process noise,
    and the sideways velocity decays).
    """
    xs = x.tolist()  # plain floats: a dozen scalar operations are cheaper outside numpy
    psi, s, r, v = xs[PSI], xs[S], xs[R], xs[V]
    decay_v = math.exp(-dt / noise.sway_tau)
    follow = -math.expm1(-dt / noise.speed_smooth_s)  # how far sl moves towards s
    if accel is not None:
        a = accel[0] - xs[BA] + v * r  # along the heading
        lat = accel[1] - xs[BL] - s * r  # to starboard, beyond turning the forward velocity
    else:
        a = lat = 0.0
    psi_mid = psi + 0.5 * r * dt  # midpoint heading, speed and sideways velocity over the step
    s_mid = s + 0.5 * a * dt
    v_mid = v + 0.5 * lat * dt
    sn, cs = math.sin(psi_mid), math.cos(psi_mid)
    decay = math.exp(-dt / noise.current_tau)
    decay_gps = math.exp(-dt / noise.gps_error_tau)
    decay_lw = math.exp(-dt / noise.idle_tau)
    xs[X] += (s_mid * sn + v_mid * cs + xs[CE]) * dt
    xs[Y] += (s_mid * cs - v_mid * sn + xs[CN]) * dt
    xs[PSI] = math.remainder(psi + r * dt, 2.0 * math.pi)
    xs[S] = s + a * dt
    xs[V] = noise.sway_rest + (v - noise.sway_rest) * decay_v + lat * dt
    xs[SL] += follow * (s - xs[SL])
    xs[CE] *= decay
    xs[CN] *= decay
    xs[GE] *= decay_gps
    xs[GN] *= decay_gps
    xs[LW] *= decay_lw
    f = _EYE.copy()
    h = 0.5 * dt  # d(mid)/d(rate)
    # derivatives of s_mid over R, V, BA and of v_mid over S, R (both 1 over their own state);
    # psi_mid's: 1 over PSI, h over R
    if accel is not None:
        s_r, s_v, s_ba, v_s, v_r, v_bl = h * v, h * r, -h, -h * r, -h * s, -h
        f[S, S], f[S, R], f[S, V], f[S, BA] = 1.0, v * dt, r * dt, -dt
        f[V, S], f[V, R], f[V, V], f[V, BL] = -r * dt, -s * dt, decay_v, -dt
    else:
        s_r = s_v = s_ba = v_s = v_r = v_bl = 0.0
        f[V, V] = decay_v
    ex, ey = sn * dt, cs * dt  # x, y per unit s_mid; per unit v_mid: (ey, -ex)
    # heading at the midpoint: x' = s_mid cs - v_mid sn, y' = -s_mid sn - v_mid cs (per dt)
    dx_dpsi = (s_mid * cs - v_mid * sn) * dt
    dy_dpsi = (-s_mid * sn - v_mid * cs) * dt
    f[X, S], f[Y, S] = ex + ey * v_s, ey - ex * v_s
    f[X, R], f[Y, R] = ex * s_r + ey * v_r + dx_dpsi * h, ey * s_r - ex * v_r + dy_dpsi * h
    f[X, V], f[Y, V] = ex * s_v + ey, ey * s_v - ex
    f[X, BA], f[Y, BA] = ex * s_ba, ey * s_ba
    f[X, BL], f[Y, BL] = ey * v_bl, -ex * v_bl
    f[X, PSI], f[Y, PSI] = dx_dpsi, dy_dpsi
    f[X, CE] = f[Y, CN] = dt
    f[PSI, R] = dt
    f[CE, CE] = f[CN, CN] = decay
    f[GE, GE] = f[GN, GN] = decay_gps
    f[LW, LW] = decay_lw
    f[SL, S], f[SL, SL] = follow, 1.0 - follow
    return np.array(xs), f


def ground_velocity(x: np.ndarray) -> tuple[float, float]:
    """(east, north) velocity over ground of a state."""
    sn, cs = math.sin(x[PSI]), math.cos(x[PSI])
    return (x[S] * sn + x[V] * cs + x[CE], x[S] * cs - x[V] * sn + x[CN])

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

A boat's velocity over ground is its speed along the heading plus the current,
    v = s (sin psi, cos psi) + (ce, cn),
so it crabs in a cross current and can hold station pointing into one (s = |c|, v = 0), which
a constant-course model cannot describe. With an accelerometer the speed follows its forward
reading, ds/dt = a - ba (strapdown: the IMU sees the boat slow down when the throttle is cut,
which no random walk can); without one the speed is a random walk (the throttle). The yaw rate
is a random walk (the rudder), the biases slow random walks, the current and the GPS error
Gauss-Markov processes. Modelling the GPS error as a state (rather than as white noise) is
what keeps the reported position covariance honest: errors correlated over tens of seconds or
minutes cannot be averaged away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

X, Y, PSI, S, R, B, CE, CN, GE, GN, BA = range(11)
STATE_NAMES = ("x", "y", "psi", "s", "r", "b", "ce", "cn", "ge", "gn", "ba")
DIM = len(STATE_NAMES)
_EYE = np.eye(DIM)


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous-time noise densities (variance per second) and the Gauss-Markov processes."""

    pos: float = 0.01  # m^2/s: waves, unmodelled sway
    heading: float = 1e-6  # rad^2/s
    speed: float = 0.01  # (m/s)^2/s without an accelerometer: throttle changes, ~0.1 m/s^2
    speed_imu: float = 0.002  # (m/s)^2/s driven by the accelerometer: its noise, sway, waves
    yaw_rate: float = 0.01  # (rad/s)^2/s: rudder changes, ~0.1 rad/s^2
    gyro_bias: float = 1e-8  # (rad/s)^2/s: bias random walk 1e-4 rad/s/sqrt(s)
    accel_bias: float = 1e-6  # (m/s^2)^2/s: bias (and levelling error) walk 1e-3 m/s^2/sqrt(s)
    current_sigma: float = 0.5  # m/s, stationary std of the current
    current_tau: float = 600.0  # s
    # the slow GPS error assumed until the receiver's fixes show what it is (gps_noise.py)
    gps_error_sigma: float = 0.7  # m per axis, stationary std
    gps_error_tau: float = 60.0  # s

    def densities(self, accelerometer: bool = False) -> np.ndarray:
        """The diagonal of Q per second; `accelerometer`: the speed follows the IMU."""
        q_current = 2.0 * self.current_sigma**2 / self.current_tau
        q_gps = 2.0 * self.gps_error_sigma**2 / self.gps_error_tau
        speed = self.speed_imu if accelerometer else self.speed
        bias = self.accel_bias if accelerometer else 0.0
        return np.array(
            [self.pos, self.pos, self.heading, speed, self.yaw_rate, self.gyro_bias]
            + [q_current, q_current, q_gps, q_gps, bias]
        )


def transition(
    x: np.ndarray, dt: float, noise: ProcessNoise, accel: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate the state by `dt` seconds (negative: back in time); return (state, Jacobian F).

    `accel` is the levelled forward accelerometer reading (m/s^2) held over the step, or None
    when there is none (the speed then stays as it is, up to the process noise).
    """
    psi, s, r = x[PSI], x[S], x[R]
    a = accel - x[BA] if accel is not None else 0.0
    psi_mid = psi + 0.5 * r * dt  # midpoint heading and speed over the step
    s_mid = s + 0.5 * a * dt
    sn, cs = math.sin(psi_mid), math.cos(psi_mid)
    decay = math.exp(-dt / noise.current_tau)
    decay_gps = math.exp(-dt / noise.gps_error_tau)
    new = x.copy()
    new[X] += (s_mid * sn + x[CE]) * dt
    new[Y] += (s_mid * cs + x[CN]) * dt
    new[PSI] = math.remainder(psi + r * dt, 2.0 * math.pi)
    new[S] = s + a * dt
    new[CE] *= decay
    new[CN] *= decay
    new[GE] *= decay_gps
    new[GN] *= decay_gps
    f = _EYE.copy()
    f[X, PSI] = s_mid * cs * dt
    f[X, R] = 0.5 * s_mid * cs * dt * dt
    f[X, S] = sn * dt
    f[X, CE] = dt
    f[Y, PSI] = -s_mid * sn * dt
    f[Y, R] = -0.5 * s_mid * sn * dt * dt
    f[Y, S] = cs * dt
    f[Y, CN] = dt
    f[PSI, R] = dt
    f[CE, CE] = f[CN, CN] = decay
    f[GE, GE] = f[GN, GN] = decay_gps
    if accel is not None:
        f[S, BA] = -dt
        f[X, BA] = -0.5 * sn * dt * dt
        f[Y, BA] = -0.5 * cs * dt * dt
    return new, f


def ground_velocity(x: np.ndarray) -> tuple[float, float]:
    """(east, north) velocity over ground of a state."""
    return (
        x[S] * math.sin(x[PSI]) + x[CE],
        x[S] * math.cos(x[PSI]) + x[CN],
    )

"""Noise models of the boat's navigation sensors: GPS (5 Hz), IMU (50 Hz), attitude.

Each model turns the true state at a time into the measurement dataclass the filter takes
(`usvd.estimation.inputs`), with seeded noise (numpy Generator). The caller schedules the
samples (every `1 / rate_hz` seconds); the models keep their slowly-varying errors (GPS bias,
gyro bias) between calls and advance them by the elapsed time. Truth is in local ENU metres
(x east, y north) of a `LocalFrame`; headings clockwise from north.

The forward obstacle sensor is not here: it lives in `sim/obstacle_sensor.py`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from usvd.estimation.inputs import FIX_3D, FIX_NO_FIX, GpsFix, Heading, Imu
from usvd.geo import LocalFrame

Seed = int | np.random.Generator | None
GRAVITY = 9.80665


def _gauss_markov(value: np.ndarray, dt: float, tau: float, sigma: float, rng) -> np.ndarray:
    """Advance a first-order Gauss-Markov process (stationary std `sigma`, time constant `tau`)."""
    phi = math.exp(-dt / tau)
    return value * phi + rng.normal(0.0, sigma * math.sqrt(1.0 - phi * phi), np.shape(value))


@dataclass
class GpsModel:
    """A GPS receiver: white noise + slow Gauss-Markov bias, multipath jumps, outages.

    `sigma_m` and `bias_sigma_m` are per-axis (east, north) standard deviations. The reported
    accuracy `h_acc_m` is the receiver's honest 1-sigma of its total error,
    sqrt(sigma^2 + bias_sigma^2), unless `reported_h_acc_m` says what it claims instead (a
    receiver blind to its slow error; 0: one that reports none); a multipath outlier
    (probability `outlier_rate` per fix) jumps the position `outlier_m` metres in a random
    direction and is *not* reflected in the reported accuracy. Without a lock - inside an
    outage window `(t_start, t_end)`, or when the caller says so (`lock=False`: SITL's
    SIM_GPS1_ENABLE 0) - the receiver still reports at its rate, with fix type 1 (no fix) and
    no accuracy, and a position that still changes, as ArduPilot's GPS_RAW_INT does then.
    After each `measure`, `last_outlier` says whether that fix was a multipath outlier.
    """

    frame: LocalFrame
    seed: Seed = None
    rate_hz: float = 5.0
    sigma_m: float = 2.5
    bias_sigma_m: float = 0.7
    bias_tau_s: float = 300.0
    vel_sigma_m_s: float = 0.1
    outlier_rate: float = 0.0
    outlier_m: float = 30.0
    outages: tuple[tuple[float, float], ...] = ()
    sats: int = 12
    reported_h_acc_m: float | None = None  # what it claims instead (0: no accuracy reported)
    last_outlier: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        # separate streams, so that adding outliers or outages leaves the noise as it was
        self.rng, self._jump_rng = np.random.default_rng(self.seed).spawn(2)
        self.bias = self.rng.normal(0.0, self.bias_sigma_m, 2)  # (east, north)
        self._t_last: float | None = None

    def _claim(self) -> float | None:
        if self.reported_h_acc_m is None:
            return math.hypot(self.sigma_m, self.bias_sigma_m)
        return self.reported_h_acc_m or None

    def in_outage(self, t: float) -> bool:
        return any(t0 <= t < t1 for t0, t1 in self.outages)

    def measure(
        self, t: float, x: float, y: float, vel_e: float, vel_n: float, lock: bool = True
    ) -> GpsFix:
        """The fix the receiver reports at time `t` for a boat truly at (x, y) moving (ve, vn)
        (no fix without `lock` or inside an outage)."""
        if self._t_last is not None and t > self._t_last:
            self.bias = _gauss_markov(
                self.bias, t - self._t_last, self.bias_tau_s, self.bias_sigma_m, self.rng
            )
        self._t_last = t
        self.last_outlier = False
        ex, ey = self.bias + self.rng.normal(0.0, self.sigma_m, 2)
        dve, dvn = self.rng.normal(0.0, self.vel_sigma_m_s, 2)
        jump = self._jump_rng.random() < self.outlier_rate
        angle = self._jump_rng.uniform(0.0, 2.0 * math.pi)
        if not lock or self.in_outage(t):
            lat, lon = self.frame.to_geodetic(x + ex, y + ey)
            return GpsFix(t=t, lat=lat, lon=lon, h_acc_m=None, fix_type=FIX_NO_FIX, sats=2)
        if jump:
            ex += self.outlier_m * math.cos(angle)
            ey += self.outlier_m * math.sin(angle)
            self.last_outlier = True
        lat, lon = self.frame.to_geodetic(x + ex, y + ey)
        return GpsFix(
            t=t,
            lat=lat,
            lon=lon,
            h_acc_m=self._claim(),
            fix_type=FIX_3D,
            sats=self.sats,
            vel_n=vel_n + dvn,
            vel_e=vel_e + dve,
            vel_acc=self.vel_sigma_m_s,
        )


@dataclass
class ImuModel:
    """A MEMS IMU: the z gyro and the accelerometer, each with white noise per sample and a
    bias (a random walk from a turn-on value).

    `gyro_sigma_rad_s` is the gyro's per-sample standard deviation at `rate_hz`; `bias_walk`
    its random-walk density in rad/s per sqrt(s), the turn-on bias drawn with
    `bias_init_sigma_rad_s`. The accelerometer reads the specific force in the body frame
    (FRD): the acceleration over ground minus gravity, rotated by the hull's roll and pitch,
    with `accel_sigma` per sample and a turn-on bias of `accel_bias_sigma` per axis. The true
    current biases are `bias` and `accel_bias` (for benchmarks).
    """

    seed: Seed = None
    rate_hz: float = 50.0
    gyro_sigma_rad_s: float = 2e-3
    bias_init_sigma_rad_s: float = 5e-3
    bias_walk: float = 1e-4
    accel_sigma: float = 0.03  # m/s^2 per sample
    accel_bias_sigma: float = 0.05  # m/s^2

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.bias = float(self.rng.normal(0.0, self.bias_init_sigma_rad_s))
        self._accel_rng = self.rng.spawn(1)[0]  # its own stream: the gyro's stays as it was
        self.accel_bias = self._accel_rng.normal(0.0, self.accel_bias_sigma, 3)
        self._t_last: float | None = None

    def measure(self, t: float, yaw_rate: float, accel: tuple[float, float] | None = None,
                roll: float = 0.0, pitch: float = 0.0) -> Imu:  # fmt: skip
        """The sample at time `t`; `accel` is the (forward, starboard) acceleration over
        ground in the level frame, m/s^2 (None: a gyro without an accelerometer)."""
        if self._t_last is not None and t > self._t_last:
            self.bias += float(self.rng.normal(0.0, self.bias_walk * math.sqrt(t - self._t_last)))
        self._t_last = t
        noise = float(self.rng.normal(0.0, self.gyro_sigma_rad_s))
        rate = yaw_rate + self.bias + noise
        if accel is None:
            return Imu(t=t, rate_rad_s=rate)
        f = body_specific_force(accel[0], accel[1], roll, pitch)
        f = f + self.accel_bias + self._accel_rng.normal(0.0, self.accel_sigma, 3)
        return Imu(t=t, rate_rad_s=rate, accel=(float(f[0]), float(f[1]), float(f[2])))


def body_specific_force(a_fwd: float, a_stb: float, roll: float, pitch: float) -> np.ndarray:
    """What a level-frame acceleration (forward, starboard, m/s^2) reads on an accelerometer
    rolled and pitched by the hull: R_x(roll)' R_y(pitch)' (a - g), FRD, m/s^2."""
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    fx, fy, fz = a_fwd, a_stb, -GRAVITY
    fx, fz = cp * fx - sp * fz, sp * fx + cp * fz  # undo the pitch
    fy, fz = cr * fy + sr * fz, -sr * fy + cr * fz  # undo the roll
    return np.array([fx, fy, fz])


@dataclass
class HeadingModel:
    """The autopilot's attitude (or a compass): heading with white noise and a reported sigma;
    roll and pitch with a slowly varying error (an AHRS's levelling error, Gauss-Markov)."""

    seed: Seed = None
    rate_hz: float = 10.0
    sigma_rad: float = math.radians(2.0)
    tilt_sigma_rad: float = math.radians(0.3)
    tilt_tau_s: float = 20.0

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._tilt_rng = self.rng.spawn(1)[0]  # its own stream: the heading's stays as it was
        self.tilt_error = self._tilt_rng.normal(0.0, self.tilt_sigma_rad, 2)
        self._t_last: float | None = None

    def measure(self, t: float, heading: float, roll: float | None = None,
                pitch: float | None = None) -> Heading:  # fmt: skip
        h = heading + float(self.rng.normal(0.0, self.sigma_rad))
        h = math.remainder(h, 2.0 * math.pi)
        if roll is None or pitch is None:
            return Heading(t=t, heading_rad=h, sigma_rad=self.sigma_rad)
        if self._t_last is not None and t > self._t_last:
            self.tilt_error = _gauss_markov(
                self.tilt_error, t - self._t_last, self.tilt_tau_s, self.tilt_sigma_rad,
                self._tilt_rng,
            )  # fmt: skip
        self._t_last = t
        return Heading(t=t, heading_rad=h, sigma_rad=self.sigma_rad,
                       roll_rad=roll + float(self.tilt_error[0]),
                       pitch_rad=pitch + float(self.tilt_error[1]))  # fmt: skip

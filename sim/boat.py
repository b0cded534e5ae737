"""3-DOF (surge, sway, yaw) dynamics of a small sampling boat in current, wind and waves.

The model is Fossen's manoeuvring model with a diagonal mass matrix (rigid body + added mass),
linear + quadratic damping and the rigid-body/added-mass Coriolis terms:

    m_u du/dt = X + m_v v r - d_u1 u - d_u2 |u| u
    m_v dv/dt = Y - m_u u r - d_v1 v - d_v2 |v| v
    I_z dr/dt = N - (m_v - m_u) u v - d_r1 r - d_r2 |r| r

`u, v, r` are body velocities relative to the water (u forward, v to starboard, r clockwise seen
from above), so a uniform current simply adds to the ground velocity. Position is local ENU
metres (x east, y north, the `usvd.grid` convention); `heading` is the compass yaw in radians
(0 north, clockwise positive), as ArduPilot reports it in ATTITUDE.

Propulsion takes ArduPilot's normalised outputs, throttle and steering in [-1, 1] (steering > 0
turns to starboard): either two hulls with differential thrust (skid steering, the default,
like a BlueBoat-style catamaran) or one propeller and a rudder.

Defaults describe a ~1.5 m, ~30 kg catamaran: top speed ~2.5 m/s, turning radius ~1.9 m (about
a boat length and a quarter) at full throttle and full steering, with the hulls skidding
outwards by ~10 degrees. `BoatParams.top_speed()` and `steady_turn()` give the values the
parameters imply, which the tests check the integrator against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from usvd.grid import OBSTACLE, OccupancyGrid

AIR_DENSITY = 1.225  # kg/m^3
CONTACT_GAP = 2.0  # s clear of obstacles before a new touch counts as a new collision


def _solve_quadratic_speed(force: float, d1: float, d2: float) -> float:
    """Positive speed where linear + quadratic damping balances `force` (>= 0)."""
    if force <= 0:
        return 0.0
    if d2 == 0:
        return force / d1
    return (-d1 + math.sqrt(d1 * d1 + 4.0 * d2 * force)) / (2.0 * d2)


@dataclass(frozen=True)
class BoatParams:
    """Physical parameters of the boat. Units SI; damping in N/(m/s) and N/(m/s)^2."""

    length: float = 1.5
    beam: float = 0.6
    m_u: float = 33.0  # surge mass incl. added mass, kg
    m_v: float = 40.0  # sway mass incl. added mass, kg
    i_z: float = 8.0  # yaw inertia incl. added inertia, kg m^2
    d_u1: float = 5.0
    d_u2: float = 8.0
    d_v1: float = 80.0
    d_v2: float = 200.0
    d_r1: float = 4.0  # N m / (rad/s)
    d_r2: float = 15.0  # N m / (rad/s)^2
    propulsion: str = "differential"  # or "rudder"
    max_thrust: float = 62.5  # total forward thrust at throttle 1, N
    reverse_efficiency: float = 0.6  # reverse thrust as a fraction of forward
    motor_half_spacing: float = 0.3  # differential: lateral distance of each motor, m
    rudder_thrust_arm: float = 0.15  # rudder: yaw moment per newton of prop wash, m
    rudder_speed_gain: float = 1.0  # rudder: yaw moment per (m/s)^2 of water speed, N s^2
    windage_area: float = 0.3  # drag coefficient x area above water, m^2

    def __post_init__(self) -> None:
        if self.propulsion not in ("differential", "rudder"):
            raise ValueError(
                f"propulsion must be 'differential' or 'rudder', got {self.propulsion!r}"
            )
        for name in ("length", "beam", "m_u", "m_v", "i_z", "max_thrust"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")

    def forces(self, throttle: float, steering: float, u: float) -> tuple[float, float]:
        """Surge force X and yaw moment N from the normalised outputs at water speed `u`."""
        throttle = min(1.0, max(-1.0, throttle))
        steering = min(1.0, max(-1.0, steering))
        if self.propulsion == "differential":
            left, right = throttle + steering, throttle - steering
            scale = max(1.0, abs(left), abs(right))  # keep the steering, give up throttle
            left, right = left / scale, right / scale
            t_left, t_right = (self._motor_thrust(c, 0.5 * self.max_thrust) for c in (left, right))
            return t_left + t_right, self.motor_half_spacing * (t_left - t_right)
        thrust = self._motor_thrust(throttle, self.max_thrust)
        moment = steering * (self.rudder_thrust_arm * abs(thrust) + self.rudder_speed_gain * u * u)
        return thrust, moment

    def _motor_thrust(self, command: float, full: float) -> float:
        return command * full if command >= 0 else command * full * self.reverse_efficiency

    def _d_u2_still_air(self) -> float:
        """Quadratic surge damping including the air drag of moving through still air."""
        return self.d_u2 + 0.5 * AIR_DENSITY * self.windage_area

    def top_speed(self) -> float:
        """Steady straight-line speed at full throttle in still water and air, m/s."""
        return _solve_quadratic_speed(
            self.forces(1.0, 0.0, 0.0)[0], self.d_u1, self._d_u2_still_air()
        )

    def steady_turn(self, throttle: float = 1.0, steering: float = 1.0) -> tuple[float, float]:
        """(speed m/s, yaw rate rad/s) of the steady turn in still water and air.

        Solves the three equations of motion with all derivatives zero (sway and the Munk
        moment included); the turning radius is speed / yaw rate.
        """
        k_air = 0.5 * AIR_DENSITY * self.windage_area

        def residual(z: np.ndarray) -> list[float]:
            u, v, r = z
            x, n = self.forces(throttle, steering, u)
            k = k_air * math.hypot(u, v)
            return [
                x - k * u + self.m_v * v * r - self.d_u1 * u - self.d_u2 * abs(u) * u,
                -k * v - self.m_u * u * r - self.d_v1 * v - self.d_v2 * abs(v) * v,
                n - (self.m_v - self.m_u) * u * v - self.d_r1 * r - self.d_r2 * abs(r) * r,
            ]

        u, v, r = optimize.fsolve(residual, [self.top_speed() / 2, 0.0, 0.1 * steering])
        return math.hypot(u, v), float(r)

    def hull_points(self) -> np.ndarray:
        """Body-frame (forward, starboard) points checked for collisions: bow, sides, stern."""
        half_l, half_b = self.length / 2, self.beam / 2
        return np.array(
            [
                [half_l, 0.0],
                [half_l * 0.5, -half_b],
                [half_l * 0.5, half_b],
                [-half_l, -half_b],
                [-half_l, half_b],
            ]
        )


@dataclass
class Environment:
    """Water current and wind, both slowly varying around a mean (seeded), and waves.

    Means are (east, north) velocities in m/s; the variations are first-order Gauss-Markov
    processes with the given standard deviation and correlation time. Waves are one regular
    deep-water train of `wave_height` (crest to trough, m; 0 = none) and `wave_period` (s)
    travelling towards `wave_dir` (rad clockwise from north): the boat rides the orbital
    velocity of the surface (it surges and sways with the water) and lies on the slope (it
    rolls and pitches), which is what its IMU and GPS see of them.
    """

    current: tuple[float, float] = (0.0, 0.0)
    wind: tuple[float, float] = (0.0, 0.0)
    current_sigma: float = 0.0
    wind_sigma: float = 0.0
    tau: float = 60.0
    seed: int = 0
    wave_height: float = 0.0
    wave_period: float = 3.0
    wave_dir: float = 0.0
    _rng: np.random.Generator = field(init=False, repr=False)
    _dc: np.ndarray = field(init=False, repr=False)
    _dw: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._dc = np.zeros(2)
        self._dw = np.zeros(2)

    @classmethod
    def calm(cls) -> Environment:
        return cls()

    @classmethod
    def breezy(cls, seed: int) -> Environment:
        """A light random current (~0.1 m/s) and breeze (~3 m/s) from random directions."""
        rng = np.random.default_rng(seed)
        c_dir, w_dir = rng.uniform(0, 2 * math.pi, 2)
        c_speed, w_speed = rng.uniform(0.03, 0.12), rng.uniform(1.0, 4.0)
        return cls(
            current=(c_speed * math.sin(c_dir), c_speed * math.cos(c_dir)),
            wind=(w_speed * math.sin(w_dir), w_speed * math.cos(w_dir)),
            current_sigma=0.02,
            wind_sigma=0.8,
            seed=seed + 1,
        )

    def step(self, dt: float) -> None:
        a = math.exp(-dt / self.tau)
        b = math.sqrt(1.0 - a * a)
        self._dc = a * self._dc + b * self.current_sigma * self._rng.standard_normal(2)
        self._dw = a * self._dw + b * self.wind_sigma * self._rng.standard_normal(2)

    def current_now(self) -> tuple[float, float]:
        return (self.current[0] + self._dc[0], self.current[1] + self._dc[1])

    def wind_now(self) -> tuple[float, float]:
        return (self.wind[0] + self._dw[0], self.wind[1] + self._dw[1])

    def waves_at(self, t: float, x: float, y: float, heading: float):
        """((east, north) orbital velocity m/s, (roll, pitch) rad) of the surface at (x, y)."""
        if self.wave_height <= 0.0:
            return (0.0, 0.0), (0.0, 0.0)
        omega = 2.0 * math.pi / self.wave_period
        k = omega * omega / 9.80665  # deep water dispersion
        a = 0.5 * self.wave_height
        sb, cb = math.sin(self.wave_dir), math.cos(self.wave_dir)
        phase = k * (x * sb + y * cb) - omega * t
        speed = omega * a * math.cos(phase)  # along the direction of travel, with the crest
        slope = k * a * math.sin(phase)  # the surface rises this steeply towards wave_dir
        rel = self.wave_dir - heading
        return (speed * sb, speed * cb), (slope * math.sin(rel), slope * math.cos(rel))


@dataclass
class BoatState:
    x: float = 0.0  # east, m
    y: float = 0.0  # north, m
    heading: float = 0.0  # compass yaw, rad (0 north, clockwise)
    u: float = 0.0  # surge speed through the water, m/s
    v: float = 0.0  # sway speed through the water (starboard +), m/s
    r: float = 0.0  # yaw rate, rad/s (clockwise +)


@dataclass(frozen=True)
class Collision:
    """The boat touched an obstacle cell or left the chart."""

    t: float
    x: float
    y: float
    cell: tuple[int, int]
    off_chart: bool
    heading: float = 0.0  # the boat's, rad (0 north, clockwise)
    speed: float = 0.0  # its surge through the water, m/s

    def describe(self) -> str:
        what = "left the chart" if self.off_chart else "hit an obstacle"
        return (
            f"collision: {what} at E{self.x:.1f} N{self.y:.1f} "
            f"(cell {self.cell[0]},{self.cell[1]}), "
            f"heading {math.degrees(self.heading) % 360:.0f} deg at {self.speed:.1f} m/s"
        )


class Boat:
    """The boat moving on the truth map: integrates the dynamics and detects collisions.

    On a collision the step is undone and the boat stops dead (as if it ran aground), and the
    event is returned by `step` and kept in `collisions`; pushing on against the obstacle does
    not count again until the boat has been clear of it for CONTACT_GAP seconds.
    """

    def __init__(
        self,
        params: BoatParams | None = None,
        env: Environment | None = None,
        truth: OccupancyGrid | None = None,
        state: BoatState | None = None,
    ) -> None:
        self.params = params or BoatParams()
        self.env = env or Environment.calm()
        self.truth = truth
        self.state = state or BoatState()
        self.t = 0.0
        self.collisions: list[Collision] = []
        self._last_contact = -math.inf
        # accelerations of the last step over ground (body frame, m/s^2) for the IMU, and the
        # roll and pitch the waves give the hull (rad)
        self.accel_body = (0.0, 0.0)
        self.attitude = (0.0, 0.0)
        self.throttle = 0.0
        self.steering = 0.0

    # --- derived quantities ----------------------------------------------------------------
    def ground_velocity(self) -> tuple[float, float]:
        """(east, north) velocity over ground, m/s: through the water, current, waves."""
        s = self.state
        sh, ch = math.sin(s.heading), math.cos(s.heading)
        cx, cy = self.env.current_now()
        (wx, wy), _ = self.env.waves_at(self.t, s.x, s.y, s.heading)
        return (s.u * sh + s.v * ch + cx + wx, s.u * ch - s.v * sh + cy + wy)

    def speed_over_ground(self) -> float:
        return math.hypot(*self.ground_velocity())

    # --- integration -------------------------------------------------------------------------
    def step(self, dt: float, throttle: float, steering: float) -> Collision | None:
        """Advance by `dt` seconds with the given outputs; return a new collision, if any."""
        p, s = self.params, self.state
        self.throttle, self.steering = throttle, steering
        self.env.step(dt)
        x_force, n_moment = p.forces(throttle, steering, s.u)
        # wind drag on the superstructure, from the wind relative to the boat (earth frame)
        ve, vn = self.ground_velocity()
        we, wn = self.env.wind_now()
        re, rn = we - ve, wn - vn
        k = 0.5 * AIR_DENSITY * p.windage_area * math.hypot(re, rn)
        fe, fn = k * re, k * rn
        sh, ch = math.sin(s.heading), math.cos(s.heading)
        x_force += fe * sh + fn * ch
        y_force = fe * ch - fn * sh
        du = (x_force + p.m_v * s.v * s.r - p.d_u1 * s.u - p.d_u2 * abs(s.u) * s.u) / p.m_u
        dv = (y_force - p.m_u * s.u * s.r - p.d_v1 * s.v - p.d_v2 * abs(s.v) * s.v) / p.m_v
        dr = (
            n_moment - (p.m_v - p.m_u) * s.u * s.v - p.d_r1 * s.r - p.d_r2 * abs(s.r) * s.r
        ) / p.i_z
        prev = BoatState(s.x, s.y, s.heading, s.u, s.v, s.r)
        (w0e, w0n), _ = self.env.waves_at(self.t, s.x, s.y, s.heading)
        # semi-implicit Euler: velocities first, then positions with the new velocities
        s.u += du * dt
        s.v += dv * dt
        s.r += dr * dt
        s.heading = (s.heading + s.r * dt) % (2 * math.pi)
        self.t += dt
        ve, vn = self.ground_velocity()
        s.x += ve * dt
        s.y += vn * dt
        # acceleration over ground in the body frame: the hull's through the water (with the
        # turn) plus the water's own, riding the waves
        (w1e, w1n), self.attitude = self.env.waves_at(self.t, s.x, s.y, s.heading)
        ae, an = (w1e - w0e) / dt, (w1n - w0n) / dt
        sh, ch = math.sin(s.heading), math.cos(s.heading)
        self.accel_body = (du - s.v * s.r + ae * sh + an * ch, dv + s.u * s.r + ae * ch - an * sh)
        hit = self._check_collision()
        if hit is None:
            return None
        self.state = BoatState(prev.x, prev.y, prev.heading, 0.0, 0.0, 0.0)
        self.accel_body = (0.0, 0.0)  # held by the obstacle: no net force for the IMU to feel
        pressing = self.t - self._last_contact < CONTACT_GAP
        self._last_contact = self.t
        if pressing:
            return None  # still pushing against the obstacle: one event per contact
        self.collisions.append(hit)
        return hit

    def _check_collision(self) -> Collision | None:
        if self.truth is None:
            return None
        s = self.state
        pts = self.params.hull_points()
        sh, ch = math.sin(s.heading), math.cos(s.heading)
        east = s.x + pts[:, 0] * sh + pts[:, 1] * ch
        north = s.y + pts[:, 0] * ch - pts[:, 1] * sh
        res, (ox, oy) = self.truth.resolution, self.truth.origin
        rows = np.floor((north - oy) / res + 0.5).astype(int)
        cols = np.floor((east - ox) / res + 0.5).astype(int)
        h, w = self.truth.shape
        off = (rows < 0) | (rows >= h) | (cols < 0) | (cols >= w)
        hit = off.copy()
        inside = ~off
        hit[inside] = self.truth.cells[rows[inside], cols[inside]] == OBSTACLE
        if not hit.any():
            return None
        i = int(np.argmax(hit))
        cell = (int(rows[i]), int(cols[i]))
        return Collision(
            self.t, float(east[i]), float(north[i]), cell, bool(off[i]), s.heading, s.u
        )

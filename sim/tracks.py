"""Ground-truth boat tracks for the estimator benchmark: survey, transit, station hold.

A track is driven, not drawn: the 3-DOF boat of `sim/boat.py` (surge, sway and yaw; water
current, wind and waves) steered by the simulated Rover's own controllers (`sim.autopilot`:
GUIDED position targets with its waypoint navigation and pivot turns, LOITER, HOLD), sampled
at the IMU rate (50 Hz). So the truth has what a filter's model leaves out: sway in turns,
leeway in the wind, the surge and slope of waves, throttle and rudder as a controller moves
them, and a boat that coasts to a stop when the motors are cut.

A track carries what the sensor models and the error metrics need: position (ENU m),
heading (rad clockwise from north), yaw rate, the speed through the water along the heading
(surge) and across it (sway), the water's velocity under the boat (current and wave orbital
velocity), the acceleration over ground in the level body frame, the roll and pitch of the
hull, and whether the motors were driving. Seeded: the environment's variations come from
the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sim.autopilot import SimAutopilot, SimConfig
from sim.autopilot.modes import GUIDED, HOLD, LOITER
from sim.boat import Environment
from usvd.grid import FREE, OccupancyGrid

RATE_HZ = 50.0  # the simulated Rover's loop, 0.02 s steps
HOME = (46.2044, 6.1432)  # the datum the simulated autopilot reports in


@dataclass(frozen=True)
class Track:
    name: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    yaw_rate: np.ndarray
    speed: np.ndarray  # through the water along the heading (surge)
    sway: np.ndarray  # through the water to starboard
    water_e: np.ndarray  # the water's velocity over ground: current + waves
    water_n: np.ndarray
    waves_e: np.ndarray  # of which the waves' orbital velocity
    waves_n: np.ndarray
    accel_fwd: np.ndarray  # acceleration over ground, level body frame, m/s^2
    accel_stb: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    driving: np.ndarray  # bool: the motors were driving (not HOLD / disarmed)
    throttle: np.ndarray  # the autopilot's throttle output, -1..1 (0 when not driving)

    @cached_property  # frozen, but __dict__ takes it: arrays computed once, not per sample
    def vel_e(self) -> np.ndarray:
        """Velocity over ground, east (m/s)."""
        return self.speed * np.sin(self.heading) + self.sway * np.cos(self.heading) + self.water_e

    @cached_property
    def vel_n(self) -> np.ndarray:
        return self.speed * np.cos(self.heading) - self.sway * np.sin(self.heading) + self.water_n

    @cached_property
    def surge_over_ground(self) -> np.ndarray:
        """What the filter's speed state follows through the accelerometer: the surge plus the
        waves' orbital velocity along the heading (the accelerometer feels both)."""
        sn, cs = np.sin(self.heading), np.cos(self.heading)
        return self.speed + self.waves_e * sn + self.waves_n * cs

    @cached_property
    def sideways(self) -> np.ndarray:
        """The filter's sideways velocity: the sway plus the waves' orbital velocity across
        the heading."""
        sn, cs = np.sin(self.heading), np.cos(self.heading)
        return self.sway + self.waves_e * cs - self.waves_n * sn

    @cached_property
    def current_e(self) -> np.ndarray:
        """The water's slow drift (the filter's current state): the current without waves."""
        return self.water_e - self.waves_e

    @cached_property
    def current_n(self) -> np.ndarray:
        return self.water_n - self.waves_n


def _open_water(points: np.ndarray, margin: float = 150.0) -> OccupancyGrid:
    """A chart of open water around the points (no shore to run into)."""
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    res = 2.0
    shape = (int((hi[1] - lo[1]) / res) + 1, int((hi[0] - lo[0]) / res) + 1)
    return OccupancyGrid(np.full(shape, FREE, dtype=np.uint8), res, (float(lo[0]), float(lo[1])))


def drive(
    name: str,
    waypoints: list[tuple[float, float]],
    env: Environment,
    duration_s: float,
    seed: int = 0,
    hold: tuple[float, float] | None = None,
    loiter: bool = False,
    speed: float = 2.0,
) -> Track:
    """Drive the simulated Rover through `waypoints` (ENU m, the first is the start) in
    GUIDED, or station-keep at the first in LOITER; `hold` = (t0, t1) switches to HOLD (the
    motors stop) for that time, as ArduPilot's EKF failsafe does in a GPS outage."""
    pts = np.asarray(waypoints, dtype=float)
    start = tuple(pts[0])
    heading = math.atan2(*(pts[1] - pts[0])) if len(pts) > 1 else 0.0
    config = SimConfig(seed=seed, gps_fix_s=0.0, ekf_s=0.0, gps_bias_sigma_m=0.0,
                       disturbances=False)  # fmt: skip
    sim = SimAutopilot(_open_water(pts), start, heading, HOME, config, env=env,
                       log=lambda text: None)  # fmt: skip
    while not sim.ekf_ready:  # at once: a benchmark does not wait for a boot
        sim.step()
    sim.armed = True
    sim.set_mode(LOITER if loiter else GUIDED)
    nxt = 1

    def go() -> None:
        if not loiter and nxt < len(pts):
            sim.guidance.set_destination(*pts[nxt], speed=speed)

    go()
    n = int(duration_s * RATE_HZ)
    rec = np.zeros((n, 15))
    driving = np.zeros(n, dtype=bool)
    throttle = np.zeros(n)
    for k in range(n):
        t = k / RATE_HZ  # exact multiples of the step (sim.t accumulates rounding)
        s, boat = sim.boat.state, sim.boat
        we, wn = env.current_now()
        (oe, on), _ = env.waves_at(boat.t, s.x, s.y, s.heading)
        rec[k] = (t, s.x, s.y, s.heading, s.r, s.u, s.v, we + oe, wn + on, oe, on,
                  *boat.accel_body, *boat.attitude)  # fmt: skip
        driving[k] = sim.mode != HOLD
        throttle[k] = sim.throttle if driving[k] else 0.0
        if hold is not None and hold[0] <= t < hold[1] and sim.mode != HOLD:
            sim.set_mode(HOLD)
        elif hold is not None and t >= hold[1] and sim.mode == HOLD:
            sim.set_mode(LOITER if loiter else GUIDED)
            go()
        s = sim.boat.state
        arrived = nxt < len(pts) and math.hypot(pts[nxt][0] - s.x, pts[nxt][1] - s.y) < 3.0
        if not loiter and sim.mode == GUIDED and arrived:
            nxt = nxt + 1 if nxt + 1 < len(pts) else 1  # round the pattern again
            go()
        sim.step()
    wrapped = np.remainder(rec[:, 3] + math.pi, 2 * math.pi) - math.pi
    return Track(name, rec[:, 0], rec[:, 1], rec[:, 2], wrapped, *rec[:, 4:].T, driving,
                 throttle)  # fmt: skip


def _env(seed: int, current: tuple[float, float], wind: float, waves: float) -> Environment:
    """A seeded environment: the given mean current, a breeze of `wind` m/s from a random
    direction varying by a third, and waves of `waves` m from the wind's direction."""
    rng = np.random.default_rng(seed)
    w_dir = float(rng.uniform(0, 2 * math.pi))
    return Environment(
        current=current,
        wind=(wind * math.sin(w_dir), wind * math.cos(w_dir)),
        current_sigma=0.02,
        wind_sigma=wind / 3.0,
        seed=seed + 1,
        wave_height=waves,
        wave_period=2.5,
        wave_dir=w_dir,
    )


def lawnmower(seed: int = 0, hold: tuple[float, float] | None = None,
              duration_s: float = 420.0, legs: int = 5, leg_m: float = 150.0,
              spacing_m: float = 20.0) -> Track:  # fmt: skip
    """A survey: north/south legs joined by short cross legs, in a breeze and small waves."""
    pts = []
    for k in range(legs):
        ys = (0.0, leg_m) if k % 2 == 0 else (leg_m, 0.0)
        pts += [(k * spacing_m, ys[0]), (k * spacing_m, ys[1])]
    return drive("survey", pts, _env(seed, (0.1, 0.0), 3.0, 0.25), duration_s, seed, hold)


def transit(seed: int = 0, hold: tuple[float, float] | None = None,
            duration_s: float = 400.0) -> Track:  # fmt: skip
    """A straight transit at 60 degrees with a cross current (the boat crabs) and wind."""
    far = 2.0 * duration_s
    pts = [(0.0, 0.0), (far * math.sin(math.radians(60)), far * math.cos(math.radians(60)))]
    return drive("transit", pts, _env(seed, (-0.15, 0.2), 4.0, 0.3), duration_s, seed, hold)


def station_hold(seed: int = 0, hold: tuple[float, float] | None = None,
                 duration_s: float = 400.0) -> Track:  # fmt: skip
    """Holding a sampling point (LOITER) in a 0.36 m/s current and a breeze."""
    env = _env(seed, (0.3, -0.2), 2.0, 0.15)
    return drive("station_hold", [(0.0, 0.0)], env, duration_s, seed, hold, loiter=True)


TRACKS = {"survey": lawnmower, "transit": transit, "station_hold": station_hold}

"""The planner service: one planning job at a time in its own thread, off the event loop.

A job is a fresh plan (`plan`) or an update of a route against the cells changed since the
route's map (`update`, `usvd.control.route`); each works on a snapshot of the known map, never
the grid the loop keeps writing. `drop` forgets the running job (cancellation: its result is
never looked at); `take` hands over a finished one as `Done`, with the route it worked on.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from usvd.config import Config
from usvd.control.route import NoRoute, Route, RoutePlanner
from usvd.grid import OccupancyGrid
from usvd.planning.apf import ApfParams
from usvd.planning.clearance import Clearance

PLAN_HOLD_AFTER_S = 0.3  # a plan or repair slower than this stops the boat until it is in


def make_router(cfg: Config, resolution: float) -> RoutePlanner:
    """The configured planner with the config's APF parameters and detection zone.

    The detection zone Z x Z (cells, the paper's Table 6) is taken as the forward sector of the
    same area, radius 2 Z / sqrt(pi) cells, as `usvd.planning.hybrid` reads the paper's zone;
    never deeper than the sensor sees (`sensor.range_m`).
    """
    a = cfg.planner.apf
    params = ApfParams(k_att=a.k_att, k_rep=a.k_rep, m=a.m, d=a.influence_distance, step=a.step)
    zone = 2 * cfg.planner.detection_cells / math.sqrt(math.pi)
    return RoutePlanner(
        cfg.planner.algorithm,
        cfg.chart.safety_distance_m,
        params=params,
        detection_range=min(zone, cfg.sensor.range_m / resolution),
        clearance=Clearance(cfg.planner.clearance_m, cfg.planner.clearance_weight),
    )


@dataclass(frozen=True)
class Done:
    """A finished job: `of` the route an update worked on (None: a fresh plan); `result` a
    Route (a plan) or (Route, replanned) (an update); `error` when there is no way."""

    of: Route | None
    result: object = None
    error: NoRoute | None = None


class PlannerService:
    """The one planning job, the map changes it has not seen, and how long it has run."""

    def __init__(
        self, router: RoutePlanner, known: OccupancyGrid, clock: Callable[[], float]
    ) -> None:
        self.router, self.known, self.clock = router, known, clock
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="usvd-planner")
        self.loop: asyncio.AbstractEventLoop | None = None  # set when the daemon runs
        self.job: asyncio.Future | None = None
        self._job_route: Route | None = None  # the route an update job works on (None: a plan)
        self._started = 0.0
        self.held = False  # the boat was stopped for this job (it ran slow)
        self._unplanned: list[np.ndarray] = []  # cells changed since the route's map snapshot

    @property
    def running(self) -> bool:
        """Jobs can be submitted (the daemon's loop runs)."""
        return self.loop is not None

    @property
    def busy(self) -> bool:
        return self.job is not None and not self.job.done()

    @property
    def slow(self) -> bool:
        """The running job has taken longer than PLAN_HOLD_AFTER_S (mission clock)."""
        return self.clock() - self._started > PLAN_HOLD_AFTER_S

    def map_changed(self, cells: np.ndarray, following: bool) -> None:
        """Keep changed cells for the next update while a route is followed or a job runs."""
        if following or self.job is not None:
            self._unplanned.append(cells)

    def plan(self, start: tuple[float, float], goal: tuple[float, float]) -> None:
        """A fresh plan from `start` to `goal` on a snapshot of the known map."""
        self._submit(None, self.router.plan, self.known.copy(), start, goal)

    def measure(self, legs: list[tuple[tuple[float, float], tuple[float, float]]]) -> None:
        """The lengths over water of `legs` (start, goal), as the planner would route them:
        a job whose result is a list of metres, None where there is no route."""
        self._submit(None, self._lengths, self.known.copy(), legs)

    def _lengths(self, known: OccupancyGrid, legs) -> list[float | None]:
        out: list[float | None] = []
        for start, goal in legs:
            try:
                out.append(self.router.plan(known, start, goal).length_m)
            except NoRoute:
                out.append(None)
        return out

    def update(self, route: Route, position: tuple[float, float], leg: int) -> None:
        """Hand the planner the cells changed since the route's map, and where the boat is now
        (Fig. 2: it keeps, repairs or re-plans the route); nothing to do: no job."""
        if self._unplanned:
            cells = np.unique(np.concatenate(self._unplanned), axis=0)
            known = self.known.copy()  # the planner never sees the grid the loop writes
        elif route.pending:  # an obstruction ahead, not yet within reach: look again from here
            cells, known = np.empty((0, 2), dtype=np.intp), route.grid
        else:
            return
        self._submit(route, self.router.update, known, position, route, cells, leg)

    def _submit(self, route: Route | None, fn, *args) -> None:
        self._unplanned = []  # the snapshot in `args` holds them
        self._job_route = route
        self._started = self.clock()
        self.held = False
        self.job = self.loop.run_in_executor(self._executor, fn, *args)

    def drop(self) -> None:
        """Forget the running job (its result is never looked at) and the route's changes."""
        self.job = self._job_route = None
        self._unplanned = []

    def take(self) -> Done | None:
        """The finished job, once (None while none is finished)."""
        fut = self.job
        if fut is None or not fut.done():
            return None
        of = self._job_route
        self.job = self._job_route = None
        try:
            return Done(of, fut.result())
        except NoRoute as exc:
            return Done(of, error=exc)

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)

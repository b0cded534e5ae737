"""The mission's behaviours, one per mission phase (MOOS-IvP's BHV_* style): each is entered,
stepped once a tick while its state lasts, and left; `step(ctx)` returns the `Next` state it
wants, or None to stay. The helm (`usvd.mission.helm`) only arbitrates: it steps the
behaviour of the current state and applies what it asks for.

- `idle`: start the next queued task if the rack and the battery allow; else, or with the
  queue empty, go home; `Home` is the same, parked at home;
- `planning`: a route to the task;
- `transit`: follow it, kept up to date with the map; re-plan when stuck;
- `station_keep`: hold still at the point, then switch the pump on;
- `sample`: pump for the task's time, record the sample;
- `return_home`: drive home on a planned route; hold and disarm there.
"""

from usvd.mission.behaviours.base import Behaviour, Next
from usvd.mission.behaviours.idle import Home, Idle
from usvd.mission.behaviours.planning import Planning
from usvd.mission.behaviours.return_home import ReturnHome
from usvd.mission.behaviours.sample import Sample
from usvd.mission.behaviours.station_keep import StationKeep
from usvd.mission.behaviours.transit import Transit


def all_behaviours() -> list[Behaviour]:
    """One of each, for the helm."""
    return [Idle(), Home(), Planning(), Transit(), StationKeep(), Sample(), ReturnHome()]


__all__ = [
    "Behaviour",
    "Home",
    "Idle",
    "Next",
    "Planning",
    "ReturnHome",
    "Sample",
    "StationKeep",
    "Transit",
    "all_behaviours",
]

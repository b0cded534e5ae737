"""`python -m sim.autopilot`: the same as `usvd sim`."""

import sys

from sim.autopilot.vehicle import main

sys.exit(main())

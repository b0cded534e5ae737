"""`python -m sim.autopilot`: the same as `usvd sim`."""

import sys

from sim.autopilot.cli import main

sys.exit(main())

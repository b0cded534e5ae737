"""Rover's mode numbers (Rover/mode.h) and which of them need the autopilot's position.

Their own module because every part of the simulated autopilot asks which mode it is in: the
vehicle switches them, guidance runs them, telemetry reports them, commands request them.
"""

MANUAL, HOLD, LOITER, AUTO, RTL, GUIDED, INITIALISING = 0, 4, 5, 10, 11, 15, 16
MODE_NAMES = {
    MANUAL: "MANUAL",
    HOLD: "HOLD",
    LOITER: "LOITER",
    AUTO: "AUTO",
    RTL: "RTL",
    GUIDED: "GUIDED",
    INITIALISING: "INITIALISING",
}
AUTOPILOT_MODES = (LOITER, AUTO, RTL, GUIDED)  # is_autopilot_mode(): GUIDED_ENABLED flag
POSITION_MODES = (LOITER, AUTO, RTL, GUIDED)  # requires_position()

"""A simulated ArduPilot Rover (boat frame) that speaks real MAVLink 2 (`usvd sim`).

It behaves, towards a companion computer, the way Rover SITL (`--model motorboat`) does, as
read in Rover's sources (Rover/GCS_MAVLink_Rover.cpp, mode_guided.cpp, mode_loiter.cpp,
failsafe.cpp) and libraries/GCS_MAVLink/GCS_Common.cpp:

- TCP server, one client per port (5760 by default; accepts the next client after one leaves),
  or UDP (`udpin:` waits for a peer, `udp:`/`udpout:` sends to one); ardupilotmega dialect.
- HEARTBEAT 1 Hz as MAV_TYPE_SURFACE_BOAT / MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = Rover mode
  number, base_mode = CUSTOM_MODE_ENABLED | GUIDED_ENABLED (autopilot modes) | SAFETY_ARMED.
  Boots in INITIALISING (16), then MANUAL; GPS fix after `gps_fix_s`, EKF using GPS after
  `ekf_s` (EKF_STATUS_REPORT: POS_HORIZ_ABS set, CONST_POS_MODE clear), home set then.
- Streams in Rover's groups at SRx-like rates; REQUEST_DATA_STREAM sets a group's rate and resets
  the per-message intervals of that group; MAV_CMD_SET_MESSAGE_INTERVAL sets one message, and
  is DENIED with "No ap_message for mavlink id (N)" for a message Rover never sends
  (OBSTACLE_DISTANCE, 330). SYSTEM_TIME's UNIX time is 0 until the first GPS fix.
- MAVLink routing between its links (`sim.routing`, as ArduPilot's): the forward scanner is a
  component of its own (`sim.scanner`, compid 158, UNIX-stamped scans by default) on a serial
  port of the autopilot, and its HEARTBEAT and OBSTACLE_DISTANCE reach the other links only
  through that forwarding - to a link once something has been heard on it.
- Every COMMAND_LONG / COMMAND_INT addressed to us gets a COMMAND_ACK with Rover's result codes.
- GUIDED: SET_POSITION_TARGET_GLOBAL_INT (position only: type_mask 0x0DF8) drives there with the
  autopilot's own guidance, then station-keeps (boats loiter within LOIT_RADIUS).
- HOLD stops the motors (the boat drifts), LOITER keeps station, RTL returns home and loiters;
  the GCS failsafe (FS_GCS_ENABLE, off by default) switches to HOLD.

What is simulated rather than real: the boat (`sim.boat`), GPS / gyro / heading noise
(`sim.sensors`), the forward range sensor (`sim.obstacle_sensor`, inside the simulated scanner
component rather than on a real serial port), SIMSTATE (truth), a sampling pump on
relay 0 / servo 9 (which relays exist: RELAYn_FUNCTION, `sim.relays`), and collisions with the
truth map (reported as STATUSTEXT "SIM collision").
Time is simulated: `speedup` runs it faster than the wall clock; every interval, timeout and
rate in this package is in simulated seconds.

Modules, one job each: `vehicle` (the state and its clock: modes, arming, failsafes, battery),
`guidance` (what a mode does with the boat: waypoint pursuit, pivot turns, loiter), `pilot`
(steering and speed controllers), `telemetry` (one encoder per message sent), `streams` (when
each goes out), `commands` (what it obeys and how it answers), `links` (TCP / UDP channels),
`params` (Rover's parameter table), `config` (the simulation's settings), `modes` (Rover's mode
numbers), `angles`, and `cli` (`usvd sim`).
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from sim.autopilot.config import SimConfig  # noqa: E402
from sim.autopilot.vehicle import SimAutopilot  # noqa: E402

__all__ = ["SimAutopilot", "SimConfig"]

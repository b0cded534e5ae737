"""ArduPilot's relays as Rover has them (libraries/AP_Relay, AP_ServoRelayEvents), for `usvd sim`.

A relay instance `i` (0-based, the number MAV_CMD_DO_SET_RELAY and RELAY_STATUS use) is
configured by the parameter `RELAY{i+1}_FUNCTION`: 0 None, 1 Relay, other values give it to
another function (4 Camera, 5-8 a brushed motor's reverse, ...).

- RELAY_STATUS `present` has bit i set when RELAY{i+1}_FUNCTION is not None; `on` has it set
  when that relay is on (AP_Relay::send_relay_status).
- DO_SET_RELAY is accepted only for an instance whose function is Relay (AP_Relay::enabled);
  any other instance is answered MAV_RESULT_FAILED (GCS_MAVLINK::handle_command_do_set_relay),
  which is what Rover SITL answers for relay 5.

Rover SITL has RELAY1_PIN 13 by default, which the parameter conversion makes RELAY1_FUNCTION
Relay: relay 0 exists, the others do not. The simulator starts the same way (`--relays 0`).
"""

from __future__ import annotations

import math

NUM_RELAYS = 6  # AP_RELAY_NUM_RELAYS on most boards
FUNCTION_NONE, FUNCTION_RELAY = 0, 1
DEFAULT_RELAYS = (0,)


def function_param(instance: int) -> str:
    """The parameter that configures relay `instance` (0-based): RELAY1_FUNCTION for 0."""
    return f"RELAY{instance + 1}_FUNCTION"


# defaults (Rover SITL) and (lowest, highest, whole numbers only), for the parameter table
RELAY_PARAMS: dict[str, float] = {
    function_param(i): FUNCTION_RELAY if i in DEFAULT_RELAYS else FUNCTION_NONE
    for i in range(NUM_RELAYS)
}
RELAY_PARAM_RANGES: dict[str, tuple[float, float, bool]] = {
    name: (0, 8, True) for name in RELAY_PARAMS
}


def relay_params(instances: list[int] | tuple[int, ...]) -> dict[str, float]:
    """Parameter values making exactly `instances` relays (`usvd sim --relays 0,2`)."""
    bad = [i for i in instances if not 0 <= i < NUM_RELAYS]
    if bad:
        raise ValueError(f"relay instances are 0..{NUM_RELAYS - 1}, got {bad}")
    return {
        function_param(i): FUNCTION_RELAY if i in instances else FUNCTION_NONE
        for i in range(NUM_RELAYS)
    }


class Relays:
    """Relay outputs configured by the live parameter table (a PARAM_SET applies at once)."""

    def __init__(self, params: dict[str, float]) -> None:
        self.params = params
        self.state = [False] * NUM_RELAYS

    def function(self, instance: int) -> int:
        return int(self.params.get(function_param(instance), FUNCTION_NONE))

    def present_mask(self) -> int:
        return sum(1 << i for i in range(NUM_RELAYS) if self.function(i) != FUNCTION_NONE)

    def on_mask(self) -> int:
        return sum(1 << i for i in range(NUM_RELAYS) if self.is_on(i))

    def is_on(self, instance: int) -> bool:
        return (
            0 <= instance < NUM_RELAYS
            and self.function(instance) != FUNCTION_NONE
            and self.state[instance]
        )

    def set(self, instance: float, setting: float) -> bool:
        """AP_ServoRelayEvents::do_set_relay: 1 on, 0 off, anything else toggles; False (the
        command FAILED) for an instance that is not a configured Relay."""
        if not (math.isfinite(instance) and instance == int(instance) and math.isfinite(setting)):
            return False
        i = int(instance)
        if not 0 <= i < NUM_RELAYS or self.function(i) != FUNCTION_RELAY:
            return False
        self.state[i] = {0: False, 1: True}.get(int(setting), not self.state[i])
        return True

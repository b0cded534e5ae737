"""The autopilot's WATER_DEPTH (ardupilotmega, id 11038) into `Reading`s of depth and temperature.

ArduPilot Rover sends it only on a boat, only for a rangefinder facing down (orientation
PITCH_270), one sensor instance per message in turn (`id`), in the EXTRA3 stream group:

- `healthy` may be 0 (no recent data, out of range): such a message is counted
  `unhealthy` and gives no reading at all, its temperature included;
- `time_boot_ms` is the send time, not the measurement's: the caller maps it onto the mission
  clock and passes it as `time` (the measurement is at most one rangefinder period older);
- `distance` is along the beam, uncorrected for roll and pitch, as an NMEA sounder's depth
  is; an echosounder's wide beam returns the nearest bottom anyway at a boat's small tilts;
- `temperature` is 0 when the sensor has none: exactly 0.0 is taken as no temperature (counted
  in `no_temperature`, not as a drop), so a sensor-less rangefinder gives depth only;
- lat/lng are the AHRS position; readings are georeferenced from the pose history instead.

Each sensor is instrument `NAME.ID`; NaN, infinities, a negative or out-of-range value are
counted by reason and dropped, as for NMEA instruments.
"""

from __future__ import annotations

from usvd.instruments.config import WaterDepthConfig
from usvd.instruments.readings import InstrumentInput, Reading


class WaterDepth(InstrumentInput):
    """WATER_DEPTH messages into readings, with drop counts (`drops`)."""

    def __init__(self, config: WaterDepthConfig | None = None) -> None:
        self.config = config or WaterDepthConfig()
        super().__init__(self.config.name)
        self.no_temperature = 0
        self.healthy: bool | None = None  # the last message's flag; None before the first

    def message(self, msg, time: float) -> list[Reading]:
        """The readings in one WATER_DEPTH sent at mission time `time`."""
        self.healthy = bool(msg.healthy)
        if not msg.healthy:
            self.drops.drop("unhealthy", f"sensor {msg.id}")
            return []
        instrument = f"{self.config.name}.{msg.id}"
        out = []
        if self.drops.check("depth", msg.distance, self.config.depth):
            out.append(Reading("depth", float(msg.distance), "m", instrument, time))
        if msg.temperature == 0.0:
            self.no_temperature += 1
        elif self.drops.check("temperature", msg.temperature, self.config.temperature):
            out.append(Reading("temperature", float(msg.temperature), "degC", instrument, time))
        self.readings += len(out)
        return out

    def health(self) -> dict:
        """Plain data for status, messages without a temperature, the last `healthy` flag."""
        return {
            **super().health(),
            "no_temperature": self.no_temperature,
            "healthy": self.healthy,
        }

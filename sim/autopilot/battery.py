"""The simulated boat's battery: a 4S lithium pack drained by thrust, the pump and the
electronics, measured as Rover's analog voltage + current monitor (BATT_MONITOR 4) reports it.

What Rover reports (AP_BattMonitor, GCS_Common.cpp send_battery_status / SYS_STATUS): the
consumed charge integrated from the current (mAh) and energy (Wh), the remaining capacity as
100 x (BATT_CAPACITY - consumed) / BATT_CAPACITY, the pack voltage under load (no per-cell
voltages: the pack voltage goes in the first cell, the others are UINT16_MAX), the current in
centiamperes. The voltage follows a lithium cell's open-circuit curve with state of charge,
minus the sag of the pack's internal resistance under the current drawn. An empty pack stops
the motors (the ESCs' low-voltage cut-off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CELLS = 4
# open-circuit volts of one lithium cell against its state of charge (0..1)
SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
CELL_V = (3.27, 3.61, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.93, 4.00, 4.08, 4.20)
PACK_OHM = 0.06  # internal resistance of the pack
HOTEL_A = 0.8  # autopilot, companion computer, radios
FULL_THRUST_A = 30.0  # both motors at full throttle
PUMP_A = 2.0


def current_a(throttle: float, steering: float, pump_on: bool) -> float:
    """The current drawn: electronics, the pump, and the motors, whose electrical power goes
    as thrust^1.5 (momentum theory of a propeller) and the thrust with the output."""
    effort = min(1.0, abs(throttle) + 0.5 * abs(steering))
    return HOTEL_A + FULL_THRUST_A * effort**1.5 + (PUMP_A if pump_on else 0.0)


@dataclass
class Battery:
    """Charge and energy drawn so far; `capacity_mah` is Rover's BATT_CAPACITY."""

    capacity_mah: float
    consumed_mah: float = 0.0
    consumed_wh: float = 0.0
    current: float = 0.0  # A, the latest draw

    @property
    def remaining(self) -> float:
        """State of charge, 0..1 (Rover's capacity_remaining_pct / 100)."""
        return min(1.0, max(0.0, 1.0 - self.consumed_mah / self.capacity_mah))

    @property
    def empty(self) -> bool:
        return self.consumed_mah >= self.capacity_mah

    def voltage(self) -> float:
        """The pack's voltage under the present load."""
        return CELLS * float(np.interp(self.remaining, SOC, CELL_V)) - PACK_OHM * self.current

    def drain(self, dt: float, amps: float) -> None:
        """Draw `amps` for `dt` seconds."""
        self.current = amps
        self.consumed_mah += amps * dt / 3.6
        self.consumed_wh += self.voltage() * amps * dt / 3600.0

    def time_remaining_s(self) -> int:
        """Seconds left at the present draw (0 when it cannot say, as Rover)."""
        if self.current <= 0:
            return 0
        left = max(0.0, self.capacity_mah - self.consumed_mah)
        return int(left * 3.6 / self.current)

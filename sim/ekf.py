"""The simulated autopilot's EKF as a companion computer sees it, and Rover's EKF failsafe.

What ArduPilot Rover does when its GPS goes away (measured on Rover SITL with
SIM_GPS1_ENABLE 0, and read in Rover/ekf_check.cpp, AP_NavEKF3_Control.cpp):

- EKF3 starts using GPS once aligned with a 3D fix ("EKF3 IMU0 origin set", "... is using GPS").
- Without a 3D fix it dead-reckons: its position drifts and the position variance it reports
  grows; about 7 s after the last fix it stops aiding ("EKF3 IMU0 stopped aiding"):
  EKF_STATUS_REPORT loses POS_HORIZ_ABS / VELOCITY_HORIZ and sets CONST_POS_MODE, and the
  position is held where it was (EKF3 reports the last known position).
- With the first 3D fix after that it uses GPS again.
- Rover's `ekf_check` (10 Hz, armed only): a position that is not good (horizontal position
  with CONST_POS_MODE clear) for 10 checks in a row trips the EKF failsafe ("EKF variance",
  "EKF failsafe!"); Rover then switches to HOLD if its mode needs a position (FS_EKF_ACTION 1).
  Ten good checks in a row clear it ("EKF failsafe cleared"); the mode stays HOLD.

Together: HOLD about 8 s into an outage, as on SITL. Times are simulated seconds.
"""

from __future__ import annotations

import math

import numpy as np

DEAD_RECKON_S = 7.0  # after the last 3D fix, EKF3 stops aiding
DRIFT_M_S = 0.1  # how fast the dead-reckoned position walks off
CHECK_HZ = 10.0  # Rover::ekf_check
CHECK_ITERATIONS = 10  # EKF_CHECK_ITERATIONS_MAX: 1 s of bad checks


class SimEkf:
    """The EKF's horizontal position state: aligned, aiding with GPS, dead-reckoning, stopped."""

    def __init__(self, align_s: float, seed: int = 0) -> None:
        self.align_s = align_s
        self.origin_set = False  # an EKF origin (and home) exists
        self.aiding = False  # horizontal position from GPS (or dead-reckoning since the last)
        self._last_fix: float | None = None
        angle = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi)
        self._drift = (DRIFT_M_S * math.cos(angle), DRIFT_M_S * math.sin(angle))
        self._error = (0.0, 0.0)  # dead-reckoning error, ENU metres
        self._held: tuple[float, float] | None = None  # const-position mode: where it stays

    @property
    def position_ok(self) -> bool:
        """A horizontal position to navigate with (Rover's `ekf_position_ok` when armed)."""
        return self.aiding

    def dead_reckoning_s(self, t: float) -> float:
        """Seconds since the last 3D fix while aiding (0 with a fix)."""
        return 0.0 if self._last_fix is None or not self.aiding else max(0.0, t - self._last_fix)

    def update(self, t: float, dt: float, fix_3d: bool, gps_xy: tuple[float, float]) -> list[str]:
        """Advance to time `t`; `fix_3d`: the receiver's latest report is a 3D fix; `gps_xy`:
        where GPS puts the boat now. Returns the STATUSTEXTs the EKF sends now."""
        if fix_3d:
            self._last_fix = t
        if not self.origin_set:
            if fix_3d and t >= self.align_s:
                self.origin_set = self.aiding = True
                return ["EKF3 IMU0 origin set", "EKF3 IMU0 is using GPS"]
            return []
        if fix_3d:
            self._error, self._held = (0.0, 0.0), None
            if not self.aiding:
                self.aiding = True
                return ["EKF3 IMU0 is using GPS"]
            return []
        if self.aiding:
            ex, ey = self._error
            self._error = (ex + self._drift[0] * dt, ey + self._drift[1] * dt)
            if t - self._last_fix > DEAD_RECKON_S:
                self.aiding = False
                self._held = self.position(gps_xy)
                return ["EKF3 IMU0 stopped aiding"]
        return []

    def position(self, gps_xy: tuple[float, float]) -> tuple[float, float]:
        """The EKF's position given where GPS would put the boat (truth + receiver bias)."""
        if self._held is not None:
            return self._held
        return (gps_xy[0] + self._error[0], gps_xy[1] + self._error[1])

    def pos_horiz_variance(self, t: float) -> float:
        """EKF_STATUS_REPORT's normalised horizontal position variance: grows while
        dead-reckoning, ~1 when it gives up."""
        return min(1.0, 0.03 + self.dead_reckoning_s(t) / DEAD_RECKON_S)


class EkfCheck:
    """Rover::ekf_check and its failsafe (FS_EKF_ACTION: 1 Hold, 0 off)."""

    def __init__(self) -> None:
        self.fail_count = 0
        self.failsafe = False
        self._next = 0.0

    def update(self, t: float, armed: bool, position_ok: bool) -> str | None:
        """Run the 10 Hz check at time `t`; "failsafe" when it trips, "cleared" when it clears."""
        if t + 1e-9 < self._next:
            return None
        self._next = t + 1.0 / CHECK_HZ
        if not armed:
            self.fail_count = 0
            return self._clear()
        if not position_ok:
            if self.failsafe:
                return None
            self.fail_count += 1
            if self.fail_count >= CHECK_ITERATIONS:
                self.fail_count = CHECK_ITERATIONS
                self.failsafe = True
                return "failsafe"
            return None
        if self.fail_count > 0:
            self.fail_count -= 1
            if self.fail_count == 0:
                return self._clear()
        return None

    def _clear(self) -> str | None:
        if not self.failsafe:
            return None
        self.failsafe = False
        return "cleared"

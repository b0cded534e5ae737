"""Shared helpers: drive a PoseFilter with simulated sensors along a ground-truth track."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.sensors import GpsModel, HeadingModel, ImuModel
from sim.tracks import Track, transit
from usvd.estimation import GpsFix, Propulsion, Throttle
from usvd.estimation.filter import PoseFilter
from usvd.geo import LocalFrame

FRAME = LocalFrame(59.33, 18.07)
GPS_LAG_S = 0.1  # the receiver's latency, as the filter assumes by default


class Drive:
    """Feeds IMU (`imu_hz`, 50 by default; gyro and, if `accel`, accelerometer), attitude
    (10 Hz), GPS (5 Hz, stamped GPS_LAG_S after it was measured, as ArduPilot stamps it) and,
    if `propulsion`, the motors' state (1 Hz) and the throttle (2 Hz, VFR_HUD's integer
    percent) of `track` into `filt`, in timestamp order."""

    def __init__(self, filt: PoseFilter, track: Track, gps: GpsModel | None = None, seed=0,
                 accel: bool = True, propulsion: bool = False, imu_hz: float = 50.0):  # fmt: skip
        self.filt, self.track = filt, track
        self.accel, self.propulsion = accel, propulsion
        self.imu_every = round(50.0 / imu_hz)  # the track's samples per IMU sample
        self.gps = gps or GpsModel(FRAME, seed=seed)
        self.imu, self.compass = ImuModel(seed=seed + 1), HeadingModel(seed=seed + 2)
        self.k = 0
        self.gps_verdicts: list = []  # (t, verdict, was_outlier)
        self._pending: list = []  # fixes measured, not yet at the autopilot

    def run_until(self, t_end: float) -> None:
        tr = self.track
        while self.k < len(tr.t) and tr.t[self.k] <= t_end:
            k, t = self.k, float(tr.t[self.k])
            while self._pending and self._pending[0][0].t <= t + 1e-9:
                fix, outlier = self._pending.pop(0)
                self.gps_verdicts.append((fix.t, self.filt.update(fix), outlier))
            accel = (float(tr.accel_fwd[k]), float(tr.accel_stb[k])) if self.accel else None
            roll, pitch = float(tr.roll[k]), float(tr.pitch[k])
            if k % self.imu_every == 0:
                self.filt.update(self.imu.measure(t, float(tr.yaw_rate[k]), accel, roll, pitch))
            if self.propulsion and k % 50 == 0:
                self.filt.update(Propulsion(t, bool(tr.driving[k])))
            if self.propulsion and k % 25 == 0:
                self.filt.update(Throttle(t, round(float(tr.throttle[k]) * 100) / 100.0))
            if k % 5 == 0:
                self.filt.update(self.compass.measure(t, float(tr.heading[k]), roll, pitch))
            if k % 10 == 0:
                fix = self.gps.measure(t, tr.x[k], tr.y[k], tr.vel_e[k], tr.vel_n[k])
                stamped = GpsFix(**{**fix.__dict__, "t": t + GPS_LAG_S})
                self._pending.append((stamped, self.gps.last_outlier))
            self.k += 1

    def error(self) -> tuple[float, float, np.ndarray]:
        """(position error m, heading error rad, error vector east/north) at the filter's time."""
        k = self.k - 1
        est = self.filt.estimate()
        e = np.array([est.x - self.track.x[k], est.y - self.track.y[k]])
        dh = math.remainder(est.heading - self.track.heading[k], 2 * math.pi)
        return float(np.hypot(*e)), abs(dh), e


@pytest.fixture(scope="session")
def track() -> Track:
    return transit(seed=3, duration_s=200.0)

"""A water reading with the place it was measured: the plain data between the instrument
inputs, the store, the bus and the exports."""

from __future__ import annotations

from dataclasses import dataclass

# a placed thing's position fields, in the order the exports write them (readings and samples)
PLACE_FIELDS = ("lat", "lon", "x", "y", "cov_xx", "cov_xy", "cov_yy")


@dataclass(frozen=True)
class PlacedReading:
    """One reading (`usvd.instruments.readings.Reading`) georeferenced with the pose estimate
    at its time, interpolated in the pose history, and that pose's position covariance.

    `x` / `y` are metres east / north of the chart's datum; every position field is None
    when no pose covered the reading's time (it is kept, unplaced, never invented).
    """

    time: float  # mission clock, s
    quantity: str
    value: float
    unit: str
    instrument: str
    x: float | None
    y: float | None
    lat: float | None
    lon: float | None
    cov_xx: float | None  # m^2
    cov_xy: float | None
    cov_yy: float | None

"""The shore verbs' chart checks (`usvd.services.shore` in a real `Daemon`, no processes)."""

from __future__ import annotations

import pytest

from usvd.config import load_config
from usvd.daemon import Daemon
from usvd.messages import CommandRejected


def test_a_point_off_the_chart_with_lat_and_lon_swapped_says_so(tmp_path):
    cfg = load_config(
        None,
        {"state_dir": str(tmp_path / "s"), "chart.datum_lat": 47.0, "chart.datum_lon": 8.0},
    )
    d = Daemon(cfg)
    try:
        with pytest.raises(CommandRejected) as e:
            d.shore.check_point(8.0005, 47.0005)  # a spreadsheet's lon, lat
        assert e.value.reason == (
            "point (8.000500, 47.000500) is off the chart "
            "(lat and lon swapped? (47.000500, 8.000500) is on the water)"
        )
        with pytest.raises(CommandRejected) as e:
            d.shore.check_point(47.5, 8.0)  # just off the chart: no hint
        assert e.value.reason == "point (47.500000, 8.000000) is off the chart"
    finally:
        d.store.close()

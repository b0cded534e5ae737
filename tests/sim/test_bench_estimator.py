"""Smoke test of `usvd bench estimator`: it runs, prints its table and writes the JSON."""

import json
import math

from sim.bench_estimator import JSON_KEYS, main
from usvd.estimation.motion import PHYSICAL


def test_bench_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / "est.json"
    assert main(["--json", str(out), "--runs", "1", "--tracks", "station_hold", "--seed", "2",
                 "--duration", "200"]) == 0  # fmt: skip
    doc = json.loads(out.read_text())
    assert list(doc) == ["tracks"] and list(doc["tracks"]) == ["station_hold"]
    figures = doc["tracks"]["station_hold"]
    assert tuple(figures) == JSON_KEYS
    assert figures["state_dim"] == PHYSICAL  # NEES over the physical states (not the throttle's)
    assert 0 < figures["filter_rmse_m"] < figures["gps_rmse_m"]
    assert figures["outliers_total"] > 0
    assert 0 <= figures["outliers_rejected"] <= figures["outliers_total"]
    assert isinstance(figures["outage_within_3sigma"], bool)
    assert all(math.isfinite(v) for v in figures.values() if not isinstance(v, bool))
    text = capsys.readouterr().out
    assert "filter position RMSE m" in text and "targets:" in text

"""The short chaos soak CI runs: 3 boats behind a router, the fleet service, a 10-station
campaign and 15 seeded faults (kill -9 of daemons, the router and the fleet service, link cuts,
a partition longer than the lease, a GPS outage, a pump refusal, bad puts, a full disk; a boat
lost for good is left out for now, see below); every invariant must hold: each station
sampled once or failed with a reason, no sample without a confirmed pump, no station lost, no
collision."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.alone  # three boats, a router and the fleet service


@pytest.mark.faults  # GPS outages among the faults: a re-anchor is allowed
@pytest.mark.timeout(900)
def test_a_short_soak_keeps_every_invariant(tmp_path):
    out = tmp_path / "chaos.json"
    done = subprocess.run(
        [sys.executable, "-m", "usvd.cli", "bench", "chaos", "--boats", "3", "--stations", "10",
         "--faults", "15", "--seed", "3", "--fault-gap-s", "3", "--workdir", str(tmp_path / "w"),
         "--json", str(out)],
        capture_output=True, text=True, timeout=880,
    )  # fmt: skip
    report = json.loads(out.read_text())["soak"]
    assert done.returncode == 0, done.stdout[-4000:]
    assert report["violations"] == []
    assert sum(report["faults"].values()) >= 10, report["faults"]  # the campaign outlasted them
    assert len(report["faults"]) >= 5, report["faults"]
    assert sum(report["samples"].values()) >= 5  # most stations sampled, not all failed
    assert "invariants:" in done.stdout and "FAILED" not in done.stdout

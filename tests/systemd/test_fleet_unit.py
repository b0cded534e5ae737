"""systemd/usvd-fleet.service: the fleet service's unit, like the daemon's."""

from __future__ import annotations

import configparser
import shutil
import subprocess
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "usvd-fleet.service"


def test_the_fleet_unit_runs_the_service_restarts_it_but_not_a_second_one_and_is_hardened():
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.read_string(UNIT.read_text())
    assert cp.sections() == ["Unit", "Service", "Install"]
    s = cp["Service"]
    assert "usvd fleet serve --config /etc/usvd/fleet.toml" in s["ExecStart"]
    assert s["Restart"] == "on-failure" and s["StateDirectory"] == "usvd-fleet"
    assert "3" in s["RestartPreventExitStatus"].split()  # another fleet service holds the fleet
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp", "PrivateDevices"):
        assert s[key] == "yes", key
    assert s["ProtectSystem"] == "strict"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not here")
def test_systemd_analyze_verify_passes():
    r = subprocess.run(
        ["systemd-analyze", "verify", str(UNIT)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr

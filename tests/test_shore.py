"""`usvd shore` as a real process against a bus-only boat process, over TCP on loopback."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.bus_daemon import Boat, free_port
from usvd.shore import format_event, format_status, main

V = "shore1"


@pytest.fixture(scope="module")
def boat(tmp_path_factory):
    port = free_port()
    b = Boat(tmp_path_factory.mktemp("boat"), port, V)
    try:
        assert b.wait_line(lambda x: x == "READY"), b.lines
        b.port = port
        yield b
    finally:
        b.stop()


def shore_argv(port, *args, vessel_id=V):
    """`usvd shore` against our loopback endpoint only, as a subprocess command line."""
    return [
        sys.executable,
        "-m",
        "usvd.cli",
        "shore",
        "--vessel-id",
        vessel_id,
        "--connect",
        f"tcp/127.0.0.1:{port}",
        "--no-multicast-scouting",
        *args,
    ]


def shore(boat, *args, timeout=60):
    cmd = shore_argv(boat.port, "--timeout", "5", *args)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_sample_add_prints_the_accepted_reply(boat):
    r = shore(
        boat, "sample", "add", "--lat", "47.25", "--lon", "8.5", "--id", "c1", "--hold-s", "5"
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"schema": 1, "ok": True, "task_id": "c1", "result": "added"}
    call = boat.call("sample", lambda c: c["cmd"]["task_id"] == "c1")
    assert call["cmd"]["hold_s"] == 5.0


def test_refusals_exit_non_zero_with_the_reason(boat):
    r = shore(boat, "sample", "add", "--lat", "61", "--lon", "8.5")
    assert r.returncode == 1 and "on land" in r.stderr
    r = shore(boat, "sample", "add", "--lat", "nan", "--lon", "8.5")
    assert r.returncode == 1 and "NaN is not valid JSON" in r.stderr
    r = shore(boat, "sample", "cancel", "nobody")
    assert r.returncode == 1 and "no task nobody" in r.stderr


def test_verbs_and_cancel(boat):
    assert shore(boat, "sample", "add", "--lat", "1", "--lon", "2", "--id", "c2").returncode == 0
    r = shore(boat, "sample", "cancel", "c2")
    assert r.returncode == 0 and json.loads(r.stdout)["was"] == "queued"
    r = shore(boat, "rtl", "--reason", "weather")
    assert r.returncode == 0 and json.loads(r.stdout)["verb"] == "rtl"
    boat.call("verb", lambda c: (c["verb"], c["reason"]) == ("rtl", "weather"))


def test_status_command(boat):
    r = shore(boat, "status")
    assert r.returncode == 0 and json.loads(r.stdout)["vessel_id"] == V


def test_the_session_comes_from_the_config_file_with_the_flags_on_top(boat, tmp_path):
    cfg = tmp_path / "shore.toml"
    cfg.write_text(
        f'vessel_id = "{V}"\n[zenoh]\nconnect = ["tcp/127.0.0.1:{boat.port}"]\n'
        "multicast_scouting = false\n"
    )
    base = [sys.executable, "-m", "usvd.cli", "shore", "--config", str(cfg), "--timeout", "5"]
    r = subprocess.run([*base, "status"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["vessel_id"] == V, r.stderr
    nowhere = ["--connect", f"tcp/127.0.0.1:{free_port()}"]  # the flag replaces the file's list
    r = subprocess.run([*base, *nowhere, "status"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no status" in r.stderr


def test_no_daemon_is_an_error():
    cmd = shore_argv(free_port(), "--timeout", "1", "pause", vessel_id="nobody")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no daemon answered" in r.stderr


def test_a_vessel_id_with_wildcards_is_refused_before_any_session(capsys):
    assert main(["--vessel-id", "usv*/x", "status"]) == 1
    assert "vessel_id: vessel id must be letters" in capsys.readouterr().err


def test_watch_prints_status_events_and_liveliness(boat):
    watcher = subprocess.Popen(
        shore_argv(boat.port, "watch", "--duration", "6"),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        # the boat sees the watcher's shore token, then we make an event happen
        assert boat.wait_line(lambda x: isinstance(x, dict) and x.get("present", 0) >= 1, 20)
        r = shore(boat, "sample", "add", "--lat", "95", "--lon", "0")
        assert r.returncode == 1
        out, _ = watcher.communicate(timeout=60)
    finally:
        watcher.kill()
        watcher.wait()
    lines = out.splitlines()
    assert any(line.startswith("alive   usv/shore1/alive up") for line in lines), out
    assert any(line.startswith("status  state=idle") for line in lines), out
    assert any("command_rejected usv/shore1/rpc/sample_add: lat:" in line for line in lines), out


def test_samples_listing_accepts_record_rows_and_raw_records(capsys):
    from usvd.shore import print_samples

    rows = [
        {
            "task_id": "a",
            "status": "ok",
            "lat": 1.0,
            "lon": 2.0,
            "pump_result": "ran",
            "started_utc": "2023-11-14T22:13:20.000+00:00",
        },
        {
            "task_id": "b",
            "status": "failed",
            "lat": 1.0,
            "lon": 2.0,
            "pump_result": "no",
            "started": 1_700_000_000.0,
        },
    ]
    assert print_samples({"ok": True, "samples": rows}) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("2023-11-14T22:13:20.000+00:00  a ")
    assert out[1].startswith("2023-11-14T22:13:20+00:00  b ")
    assert out[2] == "2 sample record(s)"


def test_line_formats():
    assert format_status({"mission_state": "transit", "queue_length": 2, "links": {}}).startswith(
        "status  state=transit mode=- armed=no task=- queue=2"
    )
    ev = {"seq": 4, "severity": "warning", "kind": "command_rejected", "key": "k", "reason": "r"}
    assert format_event(ev) == "event   #4 [warning] command_rejected k: r"

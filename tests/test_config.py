"""Configuration: defaults, the documented file, overrides, and every error named by its key."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from usvd import config as cfg
from usvd.config import Config, ConfigError, load_config

REPO = Path(__file__).resolve().parents[1]
DOC_FILE = REPO / "config" / "usvd.toml"


def test_defaults_work_against_the_simulator():
    c = load_config()
    assert c.vessel_id == "usv1"
    assert c.mavlink.url == "tcp:127.0.0.1:5760"
    assert c.zenoh.mode == "peer" and c.zenoh.connect == [] and c.zenoh.listen == []
    assert not c.zenoh.multicast_scouting and not c.zenoh.insecure  # closed by default
    assert c.planner.algorithm == "hybrid"
    assert (c.planner.apf.k_att, c.planner.apf.k_rep, c.planner.apf.m) == (15.0, 4.2, 2.0)
    assert c.loop.rate_hz == 10.0
    assert c.chart.path is None


def test_documented_file_equals_the_embedded_defaults():
    assert load_config(DOC_FILE) == Config()


def test_documented_file_comments_every_key():
    text = DOC_FILE.read_text()
    lines = text.splitlines()
    for n, line in enumerate(lines):
        if "=" in line and not line.lstrip().startswith("#"):
            before = [x for x in lines[:n] if x.strip()]
            assert before and (before[-1].lstrip().startswith("#") or "=" in before[-1]), (
                f"line {n + 1} has no comment block: {line}"
            )


def test_show_output_reads_back_equal(tmp_path):
    c = load_config(
        overrides={
            "vessel_id": "boat-7",
            "zenoh.connect": ["tcp/10.0.0.1:7447"],
            "zenoh.insecure": True,
            "zenoh.access.operators": ["alice", "bob"],
        }
    )
    f = tmp_path / "c.toml"
    f.write_text(cfg.to_toml(c))
    assert load_config(f) == c


def test_file_values_then_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('vessel_id = "a"\n[mavlink]\nurl = "udpin:0.0.0.0:14550"\n')
    c = load_config(f, {"vessel_id": "b"})
    assert c.vessel_id == "b"
    assert c.mavlink.url == "udpin:0.0.0.0:14550"
    assert c.mission.capture_radius_m == Config().mission.capture_radius_m


def test_cli_overrides(tmp_path):
    p = argparse.ArgumentParser()
    cfg.add_override_args(p)
    args = p.parse_args(
        [
            "--mavlink",
            "tcp:127.0.0.1:5770",
            "--zenoh-connect",
            "tcp/127.0.0.1:7001,tcp/127.0.0.1:7002",
            "--zenoh-connect",
            "tcp/127.0.0.1:7003",
            "--zenoh-listen",
            "tcp/127.0.0.1:7004",
            "--no-multicast-scouting",
            "--vessel-id",
            "v9",
            "--state-dir",
            str(tmp_path),
        ]
    )
    c = load_config(None, cfg.overrides_from_args(args))
    assert c.mavlink.url == "tcp:127.0.0.1:5770"
    assert c.zenoh.connect == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002", "tcp/127.0.0.1:7003"]
    assert c.zenoh.listen == ["tcp/127.0.0.1:7004"]
    assert c.zenoh.multicast_scouting is False
    assert c.vessel_id == "v9"
    assert c.state_path() == tmp_path
    assert cfg.overrides_from_args(p.parse_args([])) == {}


def test_serial_mavlink_and_baud():
    c = load_config(overrides={"mavlink.url": "/dev/ttyAMA0", "mavlink.baud": 921600})
    assert c.mavlink.is_serial and c.mavlink.baud == 921600


def test_state_dir_from_systemd(monkeypatch, tmp_path):
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path))
    assert Config().state_path() == tmp_path


BAD = """\
vessel_id = "usv/1"
colour = "red"

[mavlink]
url = "tcp:localhost"
baud = -5

[zenoh]
mode = "hub"
connect = ["127.0.0.1:7447"]
password_file = "/nonexistent/pw"

[chart]
datum_lat = 91.0
resolution_m = nan
file = "/nonexistent/chart.txt"

[planner]
algorithm = "Not A Planner"

[planner.apf]
k_rep = -1

[mission]
capture_radius_m = 0
pump_relay = "one"

[failsafe]
on_gps_lost = "panic"

[loop]
rate_hz = 0
"""

BAD_KEYS = {
    "vessel_id": 1,
    "colour": 2,
    "mavlink.url": 5,
    "mavlink.baud": 6,
    "zenoh.mode": 9,
    "zenoh.connect": 10,
    "zenoh.password_file": 11,
    "chart.datum_lat": 14,
    "chart.resolution_m": 15,
    "chart.file": 16,
    "planner.algorithm": 19,
    "planner.apf.k_rep": 22,
    "mission.capture_radius_m": 25,
    "mission.pump_relay": 26,
    "failsafe.on_gps_lost": 29,
    "loop.rate_hz": 32,
}


def test_every_error_is_reported_with_key_and_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(BAD)
    with pytest.raises(ConfigError) as e:
        load_config(f)
    found = {i.key: i.line for i in e.value.issues}
    assert found == BAD_KEYS
    assert next(i for i in e.value.issues if i.key == "colour").message == "unknown key"


def test_config_check_command(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text(DOC_FILE.read_text())
    assert cfg.main(["check", str(good)]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD)
    assert cfg.main(["check", str(bad)]) == 1
    err = capsys.readouterr().err
    for key, line in BAD_KEYS.items():
        assert f"{key}: " in err and f"(line {line})" in err


def test_toml_syntax_error_names_the_line(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text('vessel_id = "a"\n[mavlink\nurl = 3\n')
    with pytest.raises(ConfigError) as e:
        load_config(f)
    assert e.value.issues[0].line == 2 and "syntax" in e.value.issues[0].message


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_bad_override_is_named():
    with pytest.raises(ConfigError) as e:
        load_config(overrides={"zenoh.listen": ["nonsense"], "mavlink.url": "x"})
    assert {i.key for i in e.value.issues} == {"zenoh.listen", "mavlink.url"}


def test_show_command_prints_effective_config(capsys):
    assert cfg.main(["show", "--vessel-id", "shown"]) == 0
    out = capsys.readouterr().out
    assert 'vessel_id = "shown"' in out and "[planner.apf]" in out


def test_zenoh_user_needs_a_password_file(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_config(None, {"zenoh.user": "boat"})
    [issue] = e.value.issues
    assert issue.key == "zenoh" and "password_file" in issue.message
    secret = tmp_path / "pw"
    secret.write_text("s3cret\n")
    zc = load_config(None, {"zenoh.user": "boat", "zenoh.password_file": str(secret)}).zenoh
    assert zc.password() == "s3cret"


# --- closed by default ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key,endpoint",
    [
        ("zenoh.listen", "tcp/0.0.0.0:7447"),
        ("zenoh.listen", "tcp/[::]:7447"),
        ("zenoh.listen", "tls/192.168.1.5:7447"),  # tls/ without its certificate: not TLS
        ("zenoh.connect", "tcp/10.0.0.1:7447"),
        ("zenoh.connect", "tcp/boat.lake.example:7447"),
    ],
)
def test_a_plain_link_off_this_machine_is_refused_naming_insecure(key, endpoint):
    with pytest.raises(ConfigError) as e:
        load_config(None, {key: [endpoint]})
    [issue] = e.value.issues
    assert issue.key == "zenoh" and f"{key} {endpoint}: not loopback" in issue.message
    assert "set zenoh.insecure = true" in issue.message
    assert load_config(None, {key: [endpoint], "zenoh.insecure": True}).zenoh.insecure


@pytest.mark.parametrize(
    "endpoint", ["tcp/127.0.0.1:7447", "tcp/127.3.2.1:1", "tcp/[::1]:7447", "tcp/localhost:9"]
)
def test_loopback_needs_nothing(endpoint):
    c = load_config(None, {"zenoh.listen": [endpoint], "zenoh.connect": [endpoint]})
    assert c.zenoh.listen == [endpoint]


def test_tls_or_user_password_open_the_network(tmp_path):
    pem = tmp_path / "x.pem"
    pem.write_text("x")
    tls = {
        "zenoh.tls_root_ca_certificate": str(pem),
        "zenoh.tls_listen_certificate": str(pem),
        "zenoh.tls_listen_private_key": str(pem),
    }
    load_config(None, {**tls, "zenoh.listen": ["tls/0.0.0.0:7447"]})
    load_config(None, {**tls, "zenoh.connect": ["tls/shore.example:7447"]})
    load_config(None, {"zenoh.dictionary_file": str(pem), "zenoh.listen": ["tcp/0.0.0.0:1"]})
    auth = {"zenoh.user": "u", "zenoh.password_file": str(pem)}
    load_config(None, {**auth, "zenoh.connect": ["tcp/10.0.0.1:7447"]})
    with pytest.raises(ConfigError, match="zenoh.listen tcp/0.0.0.0:7447"):  # TLS is per link
        load_config(None, {**tls, "zenoh.listen": ["tls/0.0.0.0:7447", "tcp/0.0.0.0:7447"]})


def test_a_client_certificate_needs_mutual_tls(tmp_path):
    pem = tmp_path / "x.pem"
    pem.write_text("x")
    pair = {"zenoh.tls_connect_certificate": str(pem), "zenoh.tls_connect_private_key": str(pem)}
    with pytest.raises(ConfigError, match="only presented with tls_enable_mtls"):
        load_config(None, pair)
    assert load_config(None, {**pair, "zenoh.tls_enable_mtls": True}).zenoh.tls_enable_mtls
    with pytest.raises(ConfigError, match="go together"):
        load_config(None, {"zenoh.tls_listen_certificate": str(pem)})


def test_access_names_are_checked():
    with pytest.raises(ConfigError) as e:
        load_config(None, {"zenoh.access.operators": ["alice", "bad name"]})
    assert e.value.issues[0].key == "zenoh.access.operators"


def test_usvd_run_refuses_an_open_listener(capsys):
    from usvd.daemon import main

    assert main(["--zenoh-listen", "tcp/0.0.0.0:7447"]) == 2
    err = capsys.readouterr().err
    assert "zenoh.listen tcp/0.0.0.0:7447: not loopback" in err and "zenoh.insecure" in err


def test_config_check_reads_the_chart_file_and_names_its_problem(tmp_path, capsys):
    chart = tmp_path / "lake.gpkg"
    chart.write_bytes(b"garbage" * 1000)
    f = tmp_path / "c.toml"
    f.write_text(f'[chart]\nfile = "{chart}"\n')
    assert cfg.main(["check", str(f)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{f}: 1 error(s)\n  chart.file: {chart}: not a GIS file GDAL can read")


def test_the_datum_is_set_whole_or_not_at_all():
    assert load_config().chart.datum is None
    assert load_config(None, {"chart.datum_lat": 47.0, "chart.datum_lon": 8.0}).chart.datum == (
        47.0, 8.0,
    )  # fmt: skip
    with pytest.raises(ConfigError, match="set together or not at all"):
        load_config(None, {"chart.datum_lat": 47.0})


def test_instruments_and_water_depth_read_and_show_back(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(
        DOC_FILE.read_text().replace("instruments = []\n", "")
        + '\n[[instruments]]\nname = "sonde"\nurl = "udp:127.0.0.1:10110"\n'
        '[instruments.xdr]\nPH = { quantity = "ph", unit = "pH", min = 0, max = 14 }\n'
        '"C1.T" = { quantity = "t2", unit = "degC", min = -5, max = 50 }\n'
        '\n[[instruments]]\nname = "sounder"\nurl = "serial:/dev/ttyUSB0:4800"\n'
        "depth = { min = 0, max = 120 }\n"
    )
    c = load_config(f)
    assert [i.name for i in c.instruments] == ["sonde", "sounder"]
    assert c.instruments[0].xdr["PH"].quantity == "ph" and c.instruments[1].depth.max == 120
    again = tmp_path / "again.toml"
    again.write_text(cfg.to_toml(c))
    assert load_config(again) == c


def test_a_udp_instrument_off_loopback_is_a_config_error_naming_its_key(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[[instruments]]\nname = "sonde"\nurl = "udp:0.0.0.0:10110"\n')
    with pytest.raises(ConfigError) as e:
        load_config(f)
    assert "instruments" in str(e.value) and "senders" in str(e.value)


def test_a_station_is_given_up_in_doubt_only_after_its_boat_could_have_started_it():
    with pytest.raises(ConfigError, match="in_doubt_after_s \\(30\\) must exceed .* \\(30\\)"):
        load_config(None, {"fleet.in_doubt_after_s": 30.0})  # 20 + 5 + 5
    cfg = load_config(None, {"fleet.lease_s": 1.5, "fleet.in_doubt_after_s": 12.0})
    assert cfg.fleet.in_doubt_after_s == 12.0

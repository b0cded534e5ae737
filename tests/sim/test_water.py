"""The simulated lake's water, the echosounder's WATER_DEPTH as Rover sends it, and the NMEA
sonde of `usvd sim --nmea`, each read over its real protocol."""

from __future__ import annotations

import contextlib
import socket
import time

import numpy as np
import pynmea2
import pytest

from sim.water import MAX_DEPTH_M, QUANTITIES, LakeFields
from tests.sim.test_autopilot import HOME, Client, Sim, mavlink, open_lake
from usvd.charts import load_chart
from usvd.geo import LocalFrame
from usvd.grid import OccupancyGrid


def lake(size: int = 100) -> OccupancyGrid:
    """A square lake of 2 m cells with a shore all round."""
    cells = np.zeros((size, size), dtype=np.uint8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = 1
    return OccupancyGrid(cells, 2.0)


def test_the_bottom_falls_away_from_the_shore_with_seeded_features():
    f = LakeFields(lake(), seed=4)
    near, mid = f.depth(4.0, 100.0), f.depth(60.0, 100.0)
    assert 0 < near < mid <= MAX_DEPTH_M + 5
    assert f.depth(0.0, 100.0) == 0.0  # the shore cell is land
    assert LakeFields(lake(), seed=4).depth(60.0, 100.0) == mid  # seeded
    xs = np.linspace(30, 170, 60)
    profile = np.array([f.depth(x, y) for x in xs for y in xs]).reshape(60, 60)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    to_land = np.minimum(np.minimum(x, 198 - x), np.minimum(y, 198 - y))
    smooth = MAX_DEPTH_M * (1 - np.exp(-to_land / 40))
    assert np.abs(profile - smooth).max() > 1.0  # shoals and holes, not only the shelf
    assert LakeFields(lake(), seed=5).depth(100.0, 100.0) != f.depth(100.0, 100.0)


def test_each_quantity_has_a_gradient_and_a_plume():
    f = LakeFields(lake(), seed=2)
    px, py = f.plume
    for q, (_, base, _, plume, _) in QUANTITIES.items():
        at_plume, far = f.value(q, px, py), f.value(q, px + 150.0, py)
        assert np.sign(at_plume - far) == np.sign(plume), q
        assert abs(at_plume - base) < abs(plume) * 1.5 + abs(base) * 0.1, q
    a, b = f.value("temperature", 20.0, 20.0), f.value("temperature", 180.0, 180.0)
    c = f.value("temperature", 20.0, 180.0)
    assert len({round(a, 6), round(b, 6), round(c, 6)}) == 3  # a gradient across the lake


def sim_fields(truth) -> LakeFields:
    """The fields of the simulator's lake (`Sim` runs with --seed 3), loaded as it loads it."""
    return LakeFields(load_chart(truth, 2.0, datum=HOME).grid, seed=3)


@pytest.fixture
def start_sim():
    """Simulators (`tests.sim.test_autopilot.Sim`), stopped after the test."""
    sims: list[Sim] = []
    try:
        yield lambda *args: sims.append(Sim(*args)) or sims[-1]
    finally:
        for sim in sims:
            sim.stop()


def true_xy(client: Client, frame: LocalFrame) -> tuple[float, float]:
    s = client.wait("SIMSTATE")
    return frame.to_enu(s.lat * 1e-7, s.lng * 1e-7)


def test_water_depth_is_sent_as_rover_does_at_the_rate_asked(start_sim, tmp_path):
    truth = tmp_path / "open_lake.txt"
    sim = start_sim("--gps-fix-after", "2", "--ekf-after", "4", "--calm", *open_lake(tmp_path))
    c = sim.client()
    try:
        c.heartbeat()
        assert c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 11038, 200_000) == 0
        assert c.rate("WATER_DEPTH", n=15) == pytest.approx(5.0, rel=0.1)
        c.wait_ekf()
        fields = sim_fields(truth)
        frame = LocalFrame(*HOME)
        errors = []
        for _ in range(20):
            x, y = true_xy(c, frame)
            m = c.wait("WATER_DEPTH")
            assert m.id == 0 and m.lat != 0 and m.time_boot_ms > 0
            if m.healthy:
                errors.append(m.distance - fields.depth(x, y))
                assert m.temperature == pytest.approx(fields.value("temperature", x, y), abs=0.3)
        assert len(errors) >= 15 and abs(np.mean(errors)) < 0.1 and np.std(errors) < 0.2
    finally:
        c.close()


def test_a_bottom_beyond_the_rangefinder_is_unhealthy_and_no_downward_one_sends_none(
    start_sim, tmp_path
):
    flags = ["--calm", *open_lake(tmp_path), "--param", "RNGFND1_MAX_CM=100"]
    c = start_sim(*flags).client()
    try:
        c.heartbeat()
        c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 11038, 100_000)
        m = c.wait("WATER_DEPTH")
        assert (m.healthy, m.distance) == (0, pytest.approx(1.0))
    finally:
        c.close()
    c = start_sim(*open_lake(tmp_path), "--param", "RNGFND1_ORIENT=0").client()
    try:
        c.heartbeat()
        c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 11038, 100_000)
        assert "WATER_DEPTH" not in c.drain(1.5)
    finally:
        c.close()


def test_the_sonde_sends_mtw_dpt_and_xdr_with_checksums_and_some_damage(start_sim, tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    port = rx.getsockname()[1]
    truth = tmp_path / "open_lake.txt"
    sim = start_sim("--calm", *open_lake(tmp_path), "--nmea", f"udp:127.0.0.1:{port}")
    c = sim.client()
    fields = sim_fields(truth)
    x, y = true_xy(c, LocalFrame(*HOME))  # the boat does not move (disarmed, calm)
    lines: list[str] = []
    end = time.monotonic() + 20
    try:
        while len(lines) < 300 and time.monotonic() < end:
            with contextlib.suppress(TimeoutError):
                lines.append(rx.recv(4096).decode().rstrip("\r\n"))
    finally:
        c.close()
        rx.close()
    good, bad, garbage = {}, 0, 0
    for line in lines:
        try:
            s = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError:
            bad += 1
            continue
        except pynmea2.ParseError:
            garbage += 1
            continue
        good.setdefault(s.sentence_type, []).append(s)
    assert set(good) == {"MTW", "DPT", "XDR"}
    assert 0 < bad < len(lines) / 10 and garbage < len(lines) / 10
    temps = [float(s.temperature) for s in good["MTW"]]
    depths = [float(s.depth) for s in good["DPT"]]
    first = good["XDR"][0].data
    xdr = {name: float(v) for name, v in zip(first[3::4], first[1::4], strict=True)}
    assert np.mean(temps) == pytest.approx(fields.value("temperature", x, y), abs=0.03)
    assert np.std(temps) == pytest.approx(QUANTITIES["temperature"][4], rel=0.5)
    assert np.mean(depths) == pytest.approx(fields.depth(x, y), abs=0.05)
    assert xdr["PH"] == pytest.approx(fields.value("ph", x, y), abs=0.1)
    assert xdr["COND"] == pytest.approx(fields.value("conductivity", x, y), abs=10)

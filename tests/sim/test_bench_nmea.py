"""`usvd bench nmea`: its flood is what it says (one good line in ten), and it runs."""

from sim import bench_nmea
from usvd.instruments.config import InstrumentConfig
from usvd.instruments.nmea import NmeaInstrument


def test_the_flood_is_one_good_line_and_nine_bad_ones_each_for_its_own_reason():
    inst = NmeaInstrument(InstrumentConfig(name="s", url="udp:127.0.0.1:1", xdr=bench_nmea.XDR))
    lines = bench_nmea.flood_lines()
    taken = [inst.line(line, 0.0) for line in lines]
    assert [len(r) for r in taken] == [3] + [0] * 9
    assert sorted(inst.drops.counts.values()) == [1] * 9


def test_a_short_run_prints_both_phases_and_the_drops(capsys):
    assert bench_nmea.main(["--seconds", "0.5", "--rate", "50"]) == 0
    out = capsys.readouterr().out
    assert "loop lateness   quiet" in out and "loop lateness flooded" in out
    assert "udp: readings" in out and "serial: readings" in out and "checksum" in out
    assert "water store:" in out and ", 0 errors" in out

"""NMEA 0183 instruments: depth, temperature and XDR quantities read; everything else counted.

The recorded text below is what a sonde and a depth sounder send, with checksums computed
as NMEA defines them (XOR of the characters between `$` and `*`), plus the classic GGA example
whose checksum is well known (*47); corrupt lines are the same sentences damaged.
"""

import math
from functools import reduce

import pytest

from usvd.instruments.config import InstrumentConfig
from usvd.instruments.nmea import FATHOM_M, FEET_M, NmeaInstrument

XDR = {
    "PH": {"quantity": "ph", "unit": "pH", "min": 0, "max": 14},
    "DO": {"quantity": "dissolved_oxygen", "unit": "mg/L", "min": 0, "max": 25},
    "COND": {"quantity": "conductivity", "unit": "uS/cm", "min": 0, "max": 100000},
    "TURB": {"quantity": "turbidity", "unit": "NTU", "min": 0, "max": 4000, "nmea_unit": "N"},
}


def nmea(body: str) -> str:
    """`$body*hh` with the checksum NMEA 0183 defines."""
    return f"${body}*{reduce(lambda a, c: a ^ ord(c), body, 0):02X}"


def sonde(**overrides) -> NmeaInstrument:
    return NmeaInstrument(
        InstrumentConfig(name="sonde", url="udp:127.0.0.1:10110", xdr=XDR, **overrides)
    )


def values(readings) -> dict[str, tuple[float, str]]:
    return {r.quantity: (r.value, r.unit) for r in readings}


def test_checksum_helper_matches_the_well_known_example():
    gga = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert nmea(gga) == f"${gga}*47"


RECORDED = [
    nmea("SDDPT,12.4,0.5,100"),
    nmea("SDDBT,40.7,f,12.4,M,6.8,F"),
    nmea("YXMTW,17.3,C"),
    nmea("YXXDR,P,7.82,,PH,C,6420,U,COND,G,8.91,M,DO,G,3.2,N,TURB"),
]


def test_recorded_sonde_text_gives_each_quantity_with_its_unit_instrument_and_time():
    inst = sonde()
    readings = [r for i, line in enumerate(RECORDED) for r in inst.line(line + "\r\n", 100.0 + i)]
    assert [(r.quantity, r.value, r.unit, r.time) for r in readings] == [
        ("depth", 12.4, "m", 100.0),
        ("depth", 12.4, "m", 101.0),
        ("temperature", 17.3, "degC", 102.0),
        ("ph", 7.82, "pH", 103.0),
        ("conductivity", 6420.0, "uS/cm", 103.0),
        ("dissolved_oxygen", 8.91, "mg/L", 103.0),
        ("turbidity", 3.2, "NTU", 103.0),
    ]
    assert {r.instrument for r in readings} == {"sonde"}
    assert inst.drops.as_dict() == {}
    assert inst.health() == {"name": "sonde", "readings": 7, "dropped": {}}


@pytest.mark.parametrize(
    ("body", "metres"),
    [
        ("SDDBT,,f,,M,5.0,F", 5.0 * FATHOM_M),  # fathoms only
        ("SDDBT,33.0,f,,M,,F", 33.0 * FEET_M),  # feet only
    ],
)
def test_dbt_without_metres_is_converted_from_what_it_has(body, metres):
    (r,) = sonde().line(nmea(body), 0.0)
    assert (r.quantity, r.unit) == ("depth", "m")
    assert math.isclose(r.value, metres)


def test_input_that_cannot_be_true_or_read_is_counted_by_reason_and_dropped():
    inst = sonde(talkers=["SD", "YX", "GP"], depth={"min": 0, "max": 200})
    good_dpt = nmea("SDDPT,12.4,0.5")
    corrupt = {
        "checksum": [good_dpt[:-2] + "00", good_dpt.replace("12.4", "13.4")],
        "no_checksum": ["$SDDPT,12.4,0.5"],
        "garbage": ["hello world", "", "$", "*7F", "$,,,,*00"],
        "unknown_talker": [nmea("ZZDPT,12.4,0.5")],
        "unknown_sentence": [nmea("SDQQQ,1,2")],
        "unused_sentence": ["$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"],
        "too_long": [nmea("YXXDR," + ",".join(["P,7.0,,PH"] * 1000))],  # about 10 kB
        "not_text": [b"\x00\xff\xfe$SDDPT\x01\x02\r\n", bytes(range(256))],
        "malformed": [nmea("SDDPT,deep,0.5"), nmea("SDDBT,,f,x1,M,,F"), nmea("YXXDR,P,7.1,")],
        "no_value": [nmea("SDDPT,,0.5"), nmea("SDDBT,,f,,M,,F"), nmea("YXMTW,,C")],
        "not_finite": [nmea("SDDPT,NaN,0"), nmea("YXMTW,inf,C"), nmea("YXXDR,P,-inf,,PH")],
        "negative_depth": [nmea("SDDPT,-3.0,0.5")],
        "out_of_range": [nmea("SDDPT,250.0,0"), nmea("YXMTW,99.0,C"), nmea("YXXDR,P,15.2,,PH")],
        "unit": [nmea("YXMTW,63.1,F"), nmea("YXXDR,G,3.2,F,TURB")],
        "unmapped_transducer": [nmea("YXXDR,C,17.0,C,TEMP")],
    }
    for lines in corrupt.values():
        for line in lines:
            assert inst.line(line, 5.0) == [], line
    assert inst.drops.as_dict() == {reason: len(lines) for reason, lines in corrupt.items()}
    assert inst.readings == 0
    # and the instrument still reads what follows
    assert values(inst.line(good_dpt, 6.0)) == {"depth": (12.4, "m")}


def test_an_xdr_keeps_the_good_quadruplets_and_counts_the_bad_ones():
    inst = sonde()
    line = nmea("YXXDR,P,7.5,,PH,G,NaN,M,DO,X,1.0,,ORP,C,6000,U,COND,G,,N,TURB,G,x,N,TURB")
    assert values(inst.line(line, 0.0)) == {"ph": (7.5, "pH"), "conductivity": (6000.0, "uS/cm")}
    assert inst.drops.as_dict() == {
        "not_finite": 1,
        "unmapped_transducer": 1,
        "no_value": 1,
        "malformed": 1,
    }


def test_checksums_can_be_optional_and_talkers_configured():
    lax = sonde(require_checksum=False, talkers=["ZZ"])
    assert values(lax.line("$ZZMTW,12.0,C", 0.0)) == {"temperature": (12.0, "degC")}
    assert lax.line(nmea("YXMTW,12.0,C"), 0.0) == []  # YX is no longer accepted
    assert lax.drops.as_dict() == {"unknown_talker": 1}

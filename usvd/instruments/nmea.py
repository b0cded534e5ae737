"""NMEA 0183 sentences from a sonde or depth sounder into `Reading`s (parsed with pynmea2).

Read: depth (`DPT`, `DBT`, metres below the transducer; DPT's offset is not applied, as
WATER_DEPTH's distance is below the rangefinder too), water temperature (`MTW`, deg C) and
transducer readings (`XDR`, quadruplets type,value,units,name repeating), each XDR name mapped
to a quantity by the instrument's `xdr` config. Anything else is counted by reason and dropped:

- not_text: bytes that are not printable ASCII (binary noise on the port);
- too_long: a line longer than `max_line` (NMEA allows 82 characters);
- garbage: no NMEA sentence structure;
- no_checksum / checksum: a missing (when required) or wrong `*hh`;
- unknown_talker: a talker id not accepted (`talkers`, or STANDARD_TALKERS);
- unknown_sentence: a sentence type pynmea2 does not know; unused_sentence: one it knows
  that carries no water data (GGA, say), a proprietary one ($P...) or a query;
- malformed: a field that is not a number, an XDR not in quadruplets;
- no_value: an empty field (a sounder without bottom lock sends `$SDDPT,,`);
- not_finite / negative_depth / out_of_range: a value that cannot be true;
- unit: a unit other than the one expected (MTW not in C; XDR `nmea_unit`);
- unmapped_transducer: an XDR name not in the `xdr` config.
"""

from __future__ import annotations

import pynmea2

from usvd.instruments.config import InstrumentConfig
from usvd.instruments.readings import InstrumentInput, Reading

FEET_M = 0.3048
FATHOM_M = 1.8288


class NmeaInstrument(InstrumentInput):
    """One NMEA instrument's lines into readings, with its drop counts (`drops`)."""

    def __init__(self, config: InstrumentConfig) -> None:
        super().__init__(config.name)
        self.config = config
        self._talkers = config.accepted_talkers

    def line(self, raw: bytes | str, time: float) -> list[Reading]:
        """The readings in one line that arrived at mission time `time` (none if dropped)."""
        text = self._text(raw)
        if text is None:
            return []
        try:
            sentence = pynmea2.parse(text, check=self.config.require_checksum)
        except pynmea2.ChecksumError as e:
            reason = "no_checksum" if "missing" in str(e) else "checksum"
            self.drops.drop(reason, text)
            return []
        except pynmea2.SentenceTypeError:
            self.drops.drop("unknown_sentence", text)
            return []
        except (pynmea2.ParseError, ValueError):
            self.drops.drop("garbage", text)
            return []
        if isinstance(sentence, pynmea2.TalkerSentence) and sentence.talker not in self._talkers:
            self.drops.drop("unknown_talker", text)
            return []
        read = _READERS.get(type(sentence))
        if read is None:  # a known sentence without water data, proprietary ($P...), a query
            self.drops.drop("unused_sentence", text)
            return []
        try:
            values = read(self, sentence)
        except ValueError:  # not the sentence's structure (XDR not in quadruplets)
            self.drops.drop("malformed", text)
            return []
        out = [
            Reading(quantity, value, unit, self.config.name, time)
            for quantity, value, unit in values
        ]
        self.readings += len(out)
        return out

    def _text(self, raw: bytes | str) -> str | None:
        if isinstance(raw, str):
            raw = raw.encode("utf-8", "surrogateescape")
        raw = raw.rstrip(b"\r\n")
        if len(raw) > self.config.max_line:
            self.drops.drop("too_long", f"{len(raw)} bytes")
            return None
        if not raw.isascii() or any(b < 0x20 or b == 0x7F for b in raw):
            self.drops.drop("not_text", repr(raw[:40]))
            return None
        return raw.decode("ascii")

    def _value(self, field: object, what: str) -> float | None:
        """A field as a float (pynmea2 gives a Decimal, None when empty, the text when it is no
        number; XDR fields are text), or None, counted: `no_value` when empty (a sounder
        without bottom lock sends that), `malformed` when no number. NaN and infinities stay,
        for the range check to count."""
        if field is None or field == "":
            self.drops.drop("no_value", what)
            return None
        try:
            return float(field)
        except ValueError:
            self.drops.drop("malformed", f"{what} = {field!r}")
            return None

    def _depth(self, metres: float | None) -> list[tuple[str, float, str]]:
        if metres is None or not self.drops.check("depth", metres, self.config.depth):
            return []
        return [("depth", metres, "m")]

    def _dpt(self, s: pynmea2.DPT) -> list[tuple[str, float, str]]:
        return self._depth(self._value(s.depth, "DPT depth"))

    def _dbt(self, s: pynmea2.DBT) -> list[tuple[str, float, str]]:
        for field, scale in (
            (s.depth_meters, 1.0),
            (s.depth_feet, FEET_M),
            (s.depth_fathoms, FATHOM_M),
        ):
            if field is not None:
                value = self._value(field, "DBT depth")
                return self._depth(None if value is None else value * scale)
        return self._depth(self._value(None, "DBT depth"))

    def _mtw(self, s: pynmea2.MTW) -> list[tuple[str, float, str]]:
        if (s.units or "C") != "C":
            self.drops.drop("unit", f"MTW in {s.units!r}")
            return []
        value = self._value(s.temperature, "MTW temperature")
        if value is None or not self.drops.check("temperature", value, self.config.temperature):
            return []
        return [("temperature", value, "degC")]

    def _xdr(self, s: pynmea2.XDR) -> list[tuple[str, float, str]]:
        if not s.num_transducers or len(s.data) % 4:
            raise ValueError("XDR is not a list of quadruplets")
        out = []
        for i in range(s.num_transducers):
            t = s.get_transducer(i)
            spec = self.config.xdr.get(t.id)
            if spec is None:
                self.drops.drop("unmapped_transducer", f"XDR {t.id!r}")
            elif spec.nmea_unit is not None and t.units != spec.nmea_unit:
                self.drops.drop("unit", f"XDR {t.id} in {t.units!r}, expected {spec.nmea_unit!r}")
            elif (value := self._value(t.value, f"XDR {t.id}")) is not None and self.drops.check(
                spec.quantity, value, spec
            ):
                out.append((spec.quantity, value, spec.unit))
        return out


_READERS = {
    pynmea2.DPT: NmeaInstrument._dpt,
    pynmea2.DBT: NmeaInstrument._dbt,
    pynmea2.MTW: NmeaInstrument._mtw,
    pynmea2.XDR: NmeaInstrument._xdr,
}

"""Water instruments: what a boat's sonde and echosounder say, as plain readings.

- `config`: `[[instruments]]` (NMEA 0183 instruments on a serial port or UDP) and WATER_DEPTH;
- `readers`: lines from a serial port (a thread) or UDP (a datagram endpoint), never blocking
  the loop, reopened with back-off;
- `nmea`: DPT / DBT / MTW / XDR sentences into readings (pynmea2);
- `water_depth`: the autopilot's WATER_DEPTH into readings;
- `readings`: the `Reading` and the drop counts; `latest`: latest values and status entries.

Nothing here knows Zenoh or the daemon: a service wires readers to parsers and parsers to
storage and the bus.
"""

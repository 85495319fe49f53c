"""RTK GNSS receiver driver: NMEA codec + serial reader (thin wrapper), and the corrections.

Its section is :class:`drivers.serial_config.GnssPortConfig`; the controller's ``gnss:``
section extends it with what the fusion needs of the antenna (mower_ctl/config/pose.py).

The driver is the one owner of the receiver's port: it reads NMEA and writes RTCM 3 on the
same open port, interleaved, never blocking (drivers/serial_port.py). ``send_rtcm(data, now)``
takes bytes from the NTRIP client; only frames that pass their CRC-24Q (drivers/rtcm3.py) are
queued, whole, counted by message number. ``correction_age_s(now)`` is the time since the
last good frame was written to the port (inf before the first); both are in ``health()``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from drivers.nmea import NmeaStream
from drivers.rtcm3 import Rtcm3Stream
from drivers.serial_config import GnssPortConfig
from drivers.serial_port import SerialDevice
from mower_base.messages import Health


class GnssDriver(SerialDevice):
    """NMEA from the receiver; ``poll`` returns GnssFix, GnssHeading and GnssVelocity.

    Takes its section (or the controller's ``gnss`` section, which extends it), with keyword
    overrides of its fields (tests: ``GnssDriver(port=pty_path)``)."""

    def __init__(
        self, cfg: GnssPortConfig | None = None, *, name: str = "gnss", **overrides: Any
    ) -> None:
        c = dataclasses.replace(cfg or GnssPortConfig(), **overrides)
        codec = NmeaStream(require_checksum=c.require_checksum, gst_max_age_s=c.gst_max_age_s)
        super().__init__(
            name,
            c.port,
            codec,
            c.baud,
            must_exist=c.must_exist,
            stale_after_s=c.stale_after_s,
            port_file=c.port_file,
        )
        self.rtcm = Rtcm3Stream()
        self.last_rtcm_written_s = -math.inf
        self.rtcm_written = 0
        self.reader.on_sent = self._written

    def send_rtcm(self, data: bytes, now_s: float) -> int:
        """Check ``data`` (any chunk of an RTCM 3 stream) and queue its good frames for the
        receiver; returns how many were queued (a frame the buffer cannot take is dropped
        whole and counted)."""
        n = 0
        for f in self.rtcm.feed(data, now_s):
            n += self.reader.send(f)
        return n

    def _written(self, _mark: object, now_s: float) -> None:
        self.last_rtcm_written_s = now_s
        self.rtcm_written += 1

    def correction_age_s(self, now_s: float) -> float:
        """Seconds since the last good RTCM frame reached the port (inf: none yet)."""
        return now_s - self.last_rtcm_written_s

    def health(self, now_s: float | None = None) -> Health:
        h = super().health(now_s)
        if not self.rtcm_written and not sum(self.rtcm.stats.as_counters().values()):
            return h
        counters = {**h.counters, **self.rtcm.stats.as_counters()}
        counters["rtcm_written"] = self.rtcm_written
        now = self.reader._now_s if now_s is None else now_s
        age = self.correction_age_s(now)
        counters["correction_age_ms"] = round(age * 1000) if math.isfinite(age) else -1
        detail = h.detail + (
            f"; corrections {age:.1f} s old" if math.isfinite(age) else "; no corrections yet"
        )
        return Health(name=h.name, ok=h.ok, counters=counters, detail=detail)

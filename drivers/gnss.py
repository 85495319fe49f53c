"""RTK GNSS receiver driver: NMEA codec + serial reader (thin wrapper).

Its section is :class:`drivers.serial_config.GnssPortConfig`; the controller's ``gnss:``
section extends it with what the fusion needs of the antenna (mower_ctl/config/pose.py).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from drivers.nmea import NmeaStream
from drivers.serial_config import GnssPortConfig
from drivers.serial_port import SerialDevice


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

"""RTK GNSS receiver driver: NMEA codec + serial reader (thin wrapper)."""

from __future__ import annotations

from drivers.nmea import NmeaStream
from drivers.serial_port import SerialDevice


class GnssDriver(SerialDevice):
    """NMEA from the receiver; ``poll`` returns GnssFix, GnssHeading and GnssVelocity."""

    def __init__(
        self,
        port: str = "/dev/gnss",
        baud: int = 115200,
        *,
        require_checksum: bool = True,
        must_exist: bool = True,
        stale_after_s: float = 0.5,
        gst_max_age_s: float = 1.5,
        port_file: str = "",
        name: str = "gnss",
    ) -> None:
        codec = NmeaStream(require_checksum=require_checksum, gst_max_age_s=gst_max_age_s)
        super().__init__(
            name,
            port,
            codec,
            baud,
            must_exist=must_exist,
            stale_after_s=stale_after_s,
            port_file=port_file,
        )

"""RTK GNSS receiver driver: NMEA codec + serial reader (thin wrapper)."""

from __future__ import annotations

from drivers.nmea import GnssMessage, NmeaStream
from drivers.serial_port import SerialReader, port_from_file
from mower_ctl.messages import Health


class GnssDriver:
    """``start(now)`` (may raise DeviceNotFoundError), ``poll(now)``, ``health(now)``, ``close()``.

    ``port_file``: a JSON file of device paths (written by the simulator); when given, the
    port is read from it under the key ``"gnss"`` at start.
    """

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
        self.codec = NmeaStream(require_checksum=require_checksum, gst_max_age_s=gst_max_age_s)
        self._port_file = port_file
        self.reader = SerialReader(
            name, port, self.codec, baud, must_exist=must_exist, stale_after_s=stale_after_s
        )

    def start(self, now_s: float) -> None:
        if self._port_file:
            self.reader.url = port_from_file(self._port_file, self.reader.name)
        self.reader.start(now_s)

    def poll(self, now_s: float) -> list[GnssMessage]:
        return self.reader.poll(now_s)

    def health(self, now_s: float | None = None) -> Health:
        return self.reader.health(now_s)

    def close(self) -> None:
        self.reader.close()

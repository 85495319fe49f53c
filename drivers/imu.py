"""WitMotion IMU driver: codec + serial reader (thin wrapper)."""

from __future__ import annotations

from drivers.serial_port import SerialReader, port_from_file
from drivers.witmotion import WitMotionStream
from mower_ctl.messages import Health, ImuSample


class ImuDriver:
    """``start(now)`` (may raise DeviceNotFoundError), ``poll(now)``, ``health()``, ``close()``."""

    def __init__(
        self,
        port: str = "/dev/imu",
        baud: int = 115200,
        *,
        must_exist: bool = True,
        stale_after_s: float = 0.1,
        emit_on: str = "angle",
        port_file: str = "",
        name: str = "imu",
    ) -> None:
        self.codec = WitMotionStream(emit_on=emit_on)
        self._port_file = port_file
        self.reader = SerialReader(
            name, port, self.codec, baud, must_exist=must_exist, stale_after_s=stale_after_s
        )

    def start(self, now_s: float) -> None:
        if self._port_file:
            self.reader.url = port_from_file(self._port_file, self.reader.name)
        self.reader.start(now_s)

    def poll(self, now_s: float) -> list[ImuSample]:
        return self.reader.poll(now_s)

    def health(self, now_s: float | None = None) -> Health:
        return self.reader.health(now_s)

    def close(self) -> None:
        self.reader.close()

"""WitMotion IMU driver: codec + serial reader (thin wrapper)."""

from __future__ import annotations

from drivers.serial_port import SerialDevice
from drivers.witmotion import WitMotionStream


class ImuDriver(SerialDevice):
    """WitMotion frames from the IMU; ``poll`` returns ImuSample."""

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
        super().__init__(
            name,
            port,
            WitMotionStream(emit_on=emit_on),
            baud,
            must_exist=must_exist,
            stale_after_s=stale_after_s,
            port_file=port_file,
        )

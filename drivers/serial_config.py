"""The sections of the serial devices, declared beside their drivers: the GNSS receiver's
(:class:`drivers.gnss.GnssDriver`) and the IMU's (:class:`drivers.imu.ImuDriver`).

Pure (no pyserial): the controller's configuration extends them with what its fusion needs
(mower_ctl/config/pose.py), and the pure core may read them.
"""

from __future__ import annotations

from dataclasses import dataclass

from mower_base.params import param

# Serial line rates (termios; GNSS receivers and the WitMotion IMU use these).
BAUD_RATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)


@dataclass(frozen=True, slots=True)
class SerialPortConfig:
    """What every serial device's section has: how the line is opened."""

    port_file: str = param(
        "", doc="JSON of device paths written by sim_hw, read under the device's name"
    )
    baud: int = param(115200, choices=BAUD_RATES)
    must_exist: bool = param(True, doc="fail at start when the device path does not exist")


@dataclass(frozen=True, slots=True)
class GnssPortConfig(SerialPortConfig):
    port: str = param("/dev/gnss", doc="device path (udev name), pty or socket:// URL")
    stale_after_s: float = param(0.5, gt=0, le=10, doc="no message for this long: stale")
    require_checksum: bool = param(True)
    gst_max_age_s: float = param(
        1.5, gt=0, le=60, doc="GST older than this is not merged into a fix"
    )


@dataclass(frozen=True, slots=True)
class ImuPortConfig(SerialPortConfig):
    port: str = param("/dev/imu", doc="device path (udev name), pty or socket:// URL")
    stale_after_s: float = param(0.1, gt=0, le=10, doc="no message for this long: stale")

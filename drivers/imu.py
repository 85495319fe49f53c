"""WitMotion IMU driver: codec + serial reader (thin wrapper).

Its section is :class:`drivers.serial_config.ImuPortConfig`; the controller's ``imu:``
section extends it with the mounting and what the fusion uses (mower_ctl/config/pose.py).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from drivers.serial_config import ImuPortConfig
from drivers.serial_port import SerialDevice
from drivers.witmotion import WitMotionStream


class ImuDriver(SerialDevice):
    """WitMotion frames from the IMU; ``poll`` returns ImuSample (one per angle frame).

    Takes its section (or the controller's ``imu`` section, which extends it), with keyword
    overrides of its fields (tests: ``ImuDriver(port=pty_path)``)."""

    def __init__(
        self,
        cfg: ImuPortConfig | None = None,
        *,
        name: str = "imu",
        **overrides: Any,
    ) -> None:
        c = dataclasses.replace(cfg or ImuPortConfig(), **overrides)
        super().__init__(
            name,
            c.port,
            WitMotionStream(),
            c.baud,
            must_exist=c.must_exist,
            stale_after_s=c.stale_after_s,
            port_file=c.port_file,
        )

"""Open a python-can bus from configuration, and convert between python-can and codec frames.

``open_bus(cfg)`` takes any object with ``interface``, ``channel`` and ``bitrate`` (the
``drives.can`` section): ``socketcan`` on can0 on the vehicle, ``virtual`` in simulation and
tests; any other python-can interface passes through unchanged. No ``if sim:`` here.
"""

from __future__ import annotations

import logging
from typing import Any, Protocol

import can

from drivers.canopen_codec import CanFrame

log = logging.getLogger(__name__)

# Interfaces whose bitrate is a property of the link (set by `ip link`), not of the process.
_NO_BITRATE = frozenset({"socketcan", "virtual"})


class BusConfig(Protocol):
    interface: str
    channel: str
    bitrate: int


def open_bus(cfg: BusConfig, **extra: Any) -> can.BusABC:
    """A python-can bus for ``cfg``; ``extra`` keyword arguments pass to ``can.Bus``."""
    kwargs: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
    if cfg.interface not in _NO_BITRATE:
        kwargs["bitrate"] = cfg.bitrate
    if cfg.interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
    kwargs.update(extra)
    log.info("opening CAN bus %s", kwargs)
    return can.Bus(**kwargs)


def to_message(frame: CanFrame) -> can.Message:
    return can.Message(
        arbitration_id=frame.can_id, data=frame.data, is_extended_id=False, dlc=len(frame.data)
    )


def send_frame(bus: can.BusABC, frame: CanFrame) -> None:
    bus.send(to_message(frame))

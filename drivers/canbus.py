"""Open a python-can bus from configuration, and convert between python-can and codec frames.

``open_bus(cfg)`` takes the ``drives.can`` section (:class:`drivers.drive_config.CanBusConfig`):
``socketcan`` on can0 on the vehicle, ``virtual`` in simulation and tests; any other
python-can interface passes through unchanged. No ``if sim:`` here. A SocketCAN bus that
cannot open (no SocketCAN in the kernel, no such interface) raises
:class:`CanUnavailableError`, an OSError whose message says what is missing and how to get it.
"""

from __future__ import annotations

import errno
import logging
from typing import Any

import can

from drivers.canopen_codec import CanFrame
from drivers.drive_config import CanBusConfig

log = logging.getLogger(__name__)

# Interfaces whose bitrate is a property of the link (set by `ip link`), not of the process.
_NO_BITRATE = frozenset({"socketcan", "virtual"})


class CanUnavailableError(OSError):
    """The configured CAN bus cannot open; the message says why and what to do."""


def socketcan_hint(err: int | None, channel: str) -> str | None:
    """What a SocketCAN open error ``err`` (errno) means for ``channel``, or None."""
    if channel.startswith("vcan"):
        make = (
            f"create it: 'sudo modprobe vcan; sudo ip link add dev {channel} type vcan; "
            f"sudo ip link set up {channel}'"
        )
        elsewhere = "; without SocketCAN, 'make hil' runs the HIL suite in a qemu VM (README.md)"
    else:
        make = "connect the CAN adapter and set its link up (docs/deploy.md)"
        elsewhere = ""
    if err == errno.EAFNOSUPPORT:
        return (
            "this kernel has no SocketCAN (socket.AF_CAN is not supported, as in most "
            f"containers and CI machines); on Linux with the CAN modules, {make}{elsewhere}"
        )
    if err == errno.ENODEV:
        return f"SocketCAN has no network interface {channel!r}: {make}"
    return None


def open_bus(cfg: CanBusConfig, **extra: Any) -> can.BusABC:
    """A python-can bus for ``cfg``; ``extra`` keyword arguments pass to ``can.Bus``."""
    kwargs: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
    if cfg.interface not in _NO_BITRATE:
        kwargs["bitrate"] = cfg.bitrate
    if cfg.interface == "virtual":
        kwargs.setdefault("receive_own_messages", False)
    kwargs.update(extra)
    log.info("opening CAN bus %s", kwargs)
    try:
        return can.Bus(**kwargs)
    except OSError as exc:
        hint = socketcan_hint(exc.errno, cfg.channel) if cfg.interface == "socketcan" else None
        if hint is None:
            raise
        raise CanUnavailableError(
            exc.errno, f"CAN {cfg.interface}:{cfg.channel}: {hint} ({exc.strerror})"
        ) from exc


def to_message(frame: CanFrame) -> can.Message:
    return can.Message(
        arbitration_id=frame.can_id, data=frame.data, is_extended_id=False, dlc=len(frame.data)
    )


def send_frame(bus: can.BusABC, frame: CanFrame) -> None:
    bus.send(to_message(frame))

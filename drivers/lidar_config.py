"""The LiDAR's section of the configuration (``lidar:``), declared beside its driver.

The receiver (:mod:`drivers.lidar`) takes exactly this type; the controller's configuration
composes it. The mount is where the controller believes the sensor sits (its default the
nominal robot's, mower_base/robot.py).
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from mower_base.params import param
from mower_base.robot import NOMINAL, MountPose

MODELS = ("VLP16", "PuckHiRes")


@dataclass(frozen=True, slots=True)
class LidarConfig:
    model: str = param("VLP16", choices=MODELS, doc="beam geometry to decode")
    bind_address: str = param(
        "192.168.1.100", doc="this computer on the LiDAR's network (unicast: never 0.0.0.0)"
    )
    bind_port: int = param(2368, ge=0, le=65535, doc="0 = any free port (tests)")
    position_port: int | None = param(None, ge=0, le=65535, doc="position packets; None = off")
    source_address: str = param("192.168.1.201", doc="the only sender accepted")
    source_port: int | None = param(
        2368, ge=1, le=65535, doc="the sensor's UDP source port (its data port); None = any"
    )
    connect_to_source: bool = param(
        True, doc="with source_port: the kernel delivers the sensor's datagrams only"
    )
    cut_azimuth_deg: float = param(0.0, ge=0, lt=360, doc="a scan starts at this azimuth")
    return_mode: str = param(
        "auto", choices=("auto", "strongest", "last", "dual"), doc="auto = trust the packet"
    )
    rcvbuf_bytes: int = param(
        256 * 1024,
        ge=65536,
        le=1 << 28,
        doc="SO_RCVBUF request: ~0.3 s of packets (older ones are stale, a backlog drains fast)",
    )
    max_packets_per_scan: int = param(400, ge=16, le=4000, doc="emit a scan anyway beyond this")
    poll_budget_s: float = param(
        0.002, ge=0.0005, le=0.02, doc="a poll starts no chunk after this (sense task: 4 ms)"
    )
    max_datagrams_per_poll: int = param(
        128, ge=32, le=4096, doc="a poll reads no more (sensor: 15, dual 30, per 20 ms tick)"
    )
    flood_rate_factor: float = param(
        4.0, ge=1.5, le=1000, doc="flooded: datagrams arrive this many times the sensor's rate"
    )
    stale_after_s: float = param(0.5, gt=0, le=10, doc="health is not ok without a scan this long")
    min_range_m: float = param(
        0.3, ge=0, le=130, doc="closer returns are dropped (the robot itself)"
    )
    max_range_m: float = param(100.0, gt=0, le=131, doc="farther returns are dropped")
    mount: MountPose = param(
        default_factory=lambda: NOMINAL.lidar_mount, doc="where the controller believes it is"
    )

    def __post_init__(self) -> None:
        problems = [
            p
            for p in (
                _unicast_problem("bind_address", self.bind_address),
                _unicast_problem("source_address", self.source_address),
            )
            if p
        ]
        if problems:
            raise ValueError("\n".join(problems))


def _unicast_problem(key: str, value: str) -> str | None:
    """Why ``value`` is not one IPv4 unicast address (the wildcard 0.0.0.0 would take the
    datagrams of every interface, and the LiDAR needs the computer's own address), or None."""
    try:
        addr = ipaddress.IPv4Address(value)
    except ValueError:
        return f"{key}: must be an IPv4 address (got {value!r})"
    if addr.is_unspecified or addr.is_multicast or addr.packed == b"\xff" * 4:
        return f"{key}: must be one unicast address, not {addr} (got {value!r})"
    return None

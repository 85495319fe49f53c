"""The ``drives`` section: CAN bus, CANopen motor drives, wheel geometry (issue 5).

Which node and channel drives which wheel is configuration; the wheels of a side share that
side's command. Drivers read this section duck-typed (they never import this package).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from mower_base.params import param

WHEEL_NAMES = (
    "front_left",
    "middle_left",
    "rear_left",
    "front_right",
    "middle_right",
    "rear_right",
)
PROFILE_NAMES = ("zlac8015d", "cia402")
PROFILE_CHANNELS = {"zlac8015d": (1, 2), "cia402": (1,)}
# python-can 4.x's interface names (can.interfaces.VALID_INTERFACES; config may not import
# can): a typo is a configuration error here, not an exception when the bus opens.
CAN_INTERFACES = (
    "canalystii",
    "cantact",
    "etas",
    "gs_usb",
    "iscan",
    "ixxat",
    "kvaser",
    "neousys",
    "neovi",
    "nican",
    "nixnet",
    "pcan",
    "robotell",
    "seeedstudio",
    "serial",
    "slcan",
    "socketcan",
    "socketcand",
    "systec",
    "udp_multicast",
    "usb2can",
    "vector",
    "virtual",
)
BITRATES = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)


def wheel_side(wheel: str) -> str:
    """``left`` or ``right`` for a wheel name of :data:`WHEEL_NAMES`."""
    return "left" if wheel.endswith("_left") else "right"


@dataclass(frozen=True, slots=True)
class CanBusConfig:
    interface: str = param(
        "socketcan", choices=CAN_INTERFACES, doc="python-can interface: socketcan, virtual, ..."
    )
    channel: str = param("can0", doc="python-can channel: can0, vcan0, a virtual bus name")
    bitrate: int = param(500_000, choices=BITRATES, doc="bit/s (set by ip link for socketcan)")


@dataclass(frozen=True, slots=True)
class ChannelConfig:
    wheel: str = param(choices=WHEEL_NAMES)
    invert: bool = param(False, doc="motor positive turns this wheel backwards")


@dataclass(frozen=True, slots=True)
class NodeConfig:
    node_id: int = param(ge=1, le=127)
    profile: str = param(choices=PROFILE_NAMES)
    channels: Mapping[int, ChannelConfig] = param(
        keys={"ge": 1, "le": 2}, max_items=2, doc="drive channel -> wheel"
    )

    def __post_init__(self) -> None:
        allowed = PROFILE_CHANNELS[self.profile]
        if not self.channels:
            raise ValueError(f"node {self.node_id}: at least one channel is required")
        for ch in self.channels:
            if ch not in allowed:
                raise ValueError(
                    f"node {self.node_id}: profile {self.profile} has channels "
                    f"{list(allowed)} (got {ch})"
                )


@dataclass(frozen=True, slots=True)
class WheelConfig:
    radius_m: float = param(0.15, ge=0.02, le=1.0)
    gear_ratio: float = param(1.0, ge=0.01, le=1000, doc="motor revolutions per wheel revolution")
    counts_per_rev: int = param(4096, ge=1, le=1 << 24, doc="encoder counts per motor rev")


@dataclass(frozen=True, slots=True)
class BladeConfig:
    node_id: int = param(ge=1, le=127)
    profile: str = param("cia402", choices=("cia402",))
    rpm: float = param(3000.0, gt=0, le=10_000, doc="blade motor speed when on")


def _default_nodes() -> tuple[NodeConfig, ...]:
    return (
        NodeConfig(
            1,
            "zlac8015d",
            {1: ChannelConfig("front_left"), 2: ChannelConfig("front_right", invert=True)},
        ),
        NodeConfig(
            2,
            "zlac8015d",
            {1: ChannelConfig("rear_left"), 2: ChannelConfig("rear_right", invert=True)},
        ),
    )


@dataclass(frozen=True, slots=True)
class DrivesConfig:
    can: CanBusConfig = param(default_factory=CanBusConfig)
    controller_heartbeat_ms: int = param(
        100, ge=10, le=10_000, doc="our heartbeat period; the drives quick-stop when it is lost"
    )
    drive_heartbeat_timeout_ms: int = param(500, ge=20, le=60_000)
    nodes: tuple[NodeConfig, ...] = param(
        default_factory=_default_nodes, max_items=len(WHEEL_NAMES), doc="one wheel or more each"
    )
    wheel: WheelConfig = param(default_factory=WheelConfig)
    track_width_m: float = param(0.60, ge=0.1, le=5.0, doc="effective, for skid steer")
    accel_mps2: float = param(0.5, ge=0.05, le=20)
    decel_mps2: float = param(1.0, ge=0.05, le=20)
    # Optional keys (defaults derived from the ones above).
    controller_node_id: int = param(127, ge=1, le=127, doc="node id of our heartbeat")
    drive_heartbeat_ms: int | None = param(
        None, ge=10, le=10_000, doc="drives' producer period; None = timeout / 5"
    )
    consumer_heartbeat_ms: int | None = param(
        None, ge=10, le=60_000, doc="drives' timeout on our heartbeat; None = 3 x our period"
    )
    feedback_period_ms: int = param(20, ge=1, le=1000, doc="TPDO event timer")
    sdo_timeout_ms: int = param(200, ge=10, le=10_000)
    blade: BladeConfig | None = param(None, doc="blade drive, for the safety interlock")

    def __post_init__(self) -> None:
        ids = [n.node_id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"node ids must be unique (got {ids})")
        if not self.nodes:
            raise ValueError("at least one drive node is required")
        extra = [self.controller_node_id] + ([self.blade.node_id] if self.blade else [])
        for i in extra:
            if i in ids:
                raise ValueError(f"node id {i} is used twice (controller/blade vs wheels)")
        wheels = [c.wheel for n in self.nodes for c in n.channels.values()]
        if len(set(wheels)) != len(wheels):
            raise ValueError(f"each wheel is driven by one channel (got {wheels})")
        for side in ("left", "right"):
            if not any(wheel_side(w) == side for w in wheels):
                raise ValueError(f"the {side} side needs at least one wheel")
        if any(n.profile == "zlac8015d" for n in self.nodes) and self.wheel.counts_per_rev != 4096:
            raise ValueError(
                "zlac8015d reports 4096 counts per revolution: set counts_per_rev 4096"
            )
        if self.drive_heartbeat_period_ms >= self.drive_heartbeat_timeout_ms:
            raise ValueError("drive_heartbeat_ms must be shorter than drive_heartbeat_timeout_ms")
        if self.consumer_timeout_ms <= self.controller_heartbeat_ms:
            raise ValueError("consumer_heartbeat_ms must be longer than controller_heartbeat_ms")

    @property
    def drive_heartbeat_period_ms(self) -> int:
        if self.drive_heartbeat_ms is not None:
            return self.drive_heartbeat_ms
        return max(10, self.drive_heartbeat_timeout_ms // 5)

    @property
    def consumer_timeout_ms(self) -> int:
        if self.consumer_heartbeat_ms is not None:
            return self.consumer_heartbeat_ms
        return 3 * self.controller_heartbeat_ms

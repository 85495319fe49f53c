"""The ``drives`` configuration section, declared beside its owner: CAN bus, CANopen motor
drives, wheel geometry (issue 5; the controller's ``Config`` composes it as ``drives``).

Which node and channel drives which wheel is configuration; the wheels of a side share that
side's command. The rules of the wheels themselves (sides, the sign of an inverted channel,
units) are :mod:`drivers.wheels`; the drive profiles :mod:`drivers.drive_profiles`. The
defaults derived from other keys (the drives' heartbeat period, their timeout on ours) are the
properties at the end of :class:`DrivesConfig`, the one place they are written. Pure (no bus,
no python-can): the controller's pure core may read it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from drivers.drive_profiles import PROFILES
from drivers.wheels import SIDES, WHEEL_NAMES, WheelChannel, WheelUnits, wheel_side, wheel_table
from mower_base.params import param, param_like
from mower_base.robot import NOMINAL, Robot, Wheel

PROFILE_NAMES = tuple(PROFILES)
MAX_CHANNELS = max(max(p.channels) for p in PROFILES.values())  # channels of one node
# python-can 4.x's interface names (can.interfaces.VALID_INTERFACES; this module stays free of
# python-can): a typo is a configuration error here, not an exception when the bus opens.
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


@dataclass(frozen=True, slots=True)
class CanBusConfig:
    """The CAN bus of the drives (``drives.can``)."""

    interface: str = param(
        "socketcan", choices=CAN_INTERFACES, doc="python-can interface: socketcan, virtual, ..."
    )
    channel: str = param("can0", doc="python-can channel: can0, vcan0, a virtual bus name")
    bitrate: int = param(500_000, choices=BITRATES, doc="bit/s (set by ip link for socketcan)")


@dataclass(frozen=True, slots=True)
class ChannelConfig:
    """One drive channel: the wheel it turns and which way."""

    wheel: str = param(choices=WHEEL_NAMES, doc="the wheel this channel turns")
    invert: bool = param(False, doc="motor positive turns this wheel backwards")


@dataclass(frozen=True, slots=True)
class NodeConfig:
    """One CANopen drive node and the wheels its channels turn."""

    node_id: int = param(ge=1, le=127, doc="CANopen node id of the drive")
    profile: str = param(choices=PROFILE_NAMES, doc="the drive's profile (drivers/drive_profiles)")
    channels: Mapping[int, ChannelConfig] = param(
        keys={"ge": 1, "le": MAX_CHANNELS}, max_items=MAX_CHANNELS, doc="drive channel -> wheel"
    )

    def __post_init__(self) -> None:
        allowed = PROFILES[self.profile].channels
        if not self.channels:
            raise ValueError(f"node {self.node_id}: at least one channel is required")
        for ch in self.channels:
            if ch not in allowed:
                raise ValueError(
                    f"node {self.node_id}: profile {self.profile} has channels "
                    f"{list(allowed)} (got {ch})"
                )


# The wheel geometry, every wheel alike, is the robot's (the units: drivers.wheels.WheelUnits).
WheelConfig = Wheel


@dataclass(frozen=True, slots=True)
class BladeConfig:
    """The blade motor's drive: one more node on the bus, commanded in rpm."""

    node_id: int = param(ge=1, le=127, doc="CANopen node id of the blade drive")
    profile: str = param("cia402", choices=("cia402",), doc="the blade drive's profile")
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
    """The ``drives`` section: what :class:`drivers.motors.DriveSet`, the odometry and the drive
    emulators are built from."""

    can: CanBusConfig = param(default_factory=CanBusConfig, doc="the CAN bus of the drives")
    controller_heartbeat_ms: int = param(
        100, ge=10, le=10_000, doc="our heartbeat period; the drives quick-stop when it is lost"
    )
    drive_heartbeat_timeout_ms: int = param(
        500, ge=20, le=60_000, doc="a drive silent this long (heartbeat, feedback) is lost"
    )
    nodes: tuple[NodeConfig, ...] = param(
        default_factory=_default_nodes, max_items=len(WHEEL_NAMES), doc="one wheel or more each"
    )
    wheel: Wheel = param(
        default_factory=lambda: NOMINAL.wheel, doc="wheel radius, gear, encoder"
    )
    track_width_m: float = param_like(Robot, "track_width_m", NOMINAL.track_width_m)
    accel_mps2: float = param(0.5, ge=0.05, le=20, doc="the drives' speed-up ramp at the wheel")
    decel_mps2: float = param(1.0, ge=0.05, le=20, doc="the drives' slow-down ramp at the wheel")
    # Optional keys (defaults derived from the ones above).
    controller_node_id: int = param(127, ge=1, le=127, doc="node id of our heartbeat")
    drive_heartbeat_ms: int | None = param(
        None, ge=10, le=10_000, doc="drives' producer period; None = timeout / 5"
    )
    consumer_heartbeat_ms: int | None = param(
        None, ge=10, le=60_000, doc="drives' timeout on our heartbeat; None = 3 x our period"
    )
    feedback_period_ms: int = param(20, ge=1, le=1000, doc="TPDO event timer")
    sdo_timeout_ms: int = param(200, ge=10, le=10_000, doc="wait for one SDO answer at most")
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
        for side in SIDES:
            if not any(wheel_side(w) == side for w in wheels):
                raise ValueError(f"the {side} side needs at least one wheel")
        for profile in sorted({n.profile for n in self.nodes}):
            fixed = PROFILES[profile].counts_per_rev
            if fixed is not None and self.wheel.counts_per_rev != fixed:
                raise ValueError(
                    f"{profile} reports {fixed} counts per revolution: set counts_per_rev {fixed}"
                )
        if self.drive_heartbeat_period_ms >= self.drive_heartbeat_timeout_ms:
            raise ValueError("drive_heartbeat_ms must be shorter than drive_heartbeat_timeout_ms")
        if self.consumer_timeout_ms <= self.controller_heartbeat_ms:
            raise ValueError("consumer_heartbeat_ms must be longer than controller_heartbeat_ms")

    # ---------------------------------------------------------------- derived values

    @property
    def drive_heartbeat_period_ms(self) -> int:
        """The drives' producer heartbeat period: ``drive_heartbeat_ms``, else timeout / 5."""
        if self.drive_heartbeat_ms is not None:
            return self.drive_heartbeat_ms
        return max(10, self.drive_heartbeat_timeout_ms // 5)

    @property
    def consumer_timeout_ms(self) -> int:
        """The drives' timeout on our heartbeat: ``consumer_heartbeat_ms``, else 3 x our period."""
        if self.consumer_heartbeat_ms is not None:
            return self.consumer_heartbeat_ms
        return 3 * self.controller_heartbeat_ms

    @property
    def units(self) -> WheelUnits:
        """Ground <-> motor units of the wheels."""
        return WheelUnits.of(self.wheel)

    @property
    def wheel_channels(self) -> tuple[WheelChannel, ...]:
        """The wheel table: every wheel channel, node by node, channel by channel."""
        return wheel_table(self.nodes)

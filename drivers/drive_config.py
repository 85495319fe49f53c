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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from drivers.drive_profiles import PROFILES
from drivers.wheels import SIDES, WheelChannel, WheelUnits, wheel_side, wheel_table
from mower_base.params import param, param_like
from mower_base.robot import NOMINAL, WHEEL_NAMES, ChannelWiring, NodeWiring, Robot, Wheel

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


# The wiring of one drive node and of one of its channels is the robot's description's.
ChannelConfig = ChannelWiring
NodeConfig = NodeWiring


def wiring_problems(nodes: Sequence[NodeWiring], other_ids: Mapping[str, int]) -> list[str]:
    """What is wrong with a wiring of the wheel drives (the controller's ``drives`` section
    and the simulator's rig alike): each node id once (``other_ids``: the other nodes on the
    bus by role), a known profile with the channels it has, each wheel turned by one channel,
    both sides with a wheel."""
    problems = []
    if not nodes:
        problems.append("nodes: at least one drive node is required")
    ids = [n.node_id for n in nodes] + list(other_ids.values())
    for i in sorted({i for i in ids if ids.count(i) > 1}):
        roles = ", ".join(f"{role} {v}" for role, v in other_ids.items())
        problems.append(
            f"nodes: node id {i} is used twice (the wheel drives {[n.node_id for n in nodes]}"
            + (f", {roles})" if roles else ")")
        )
    for k, n in enumerate(nodes):
        profile = PROFILES.get(n.profile)
        if profile is None:
            problems.append(f"nodes[{k}].profile: one of {', '.join(PROFILES)} (got {n.profile!r})")
        elif not n.channels or set(n.channels) - set(profile.channels):
            problems.append(
                f"nodes[{k}].channels: profile {n.profile} has channels "
                f"{list(profile.channels)} (got {list(n.channels)})"
            )
    wheels = [c.wheel for n in nodes for c in n.channels.values()]
    if len(set(wheels)) != len(wheels):
        problems.append(f"nodes: each wheel is turned by one channel (got {wheels})")
    for side in SIDES:
        if nodes and not any(wheel_side(w) == side for w in wheels):
            problems.append(f"nodes: the {side} side needs at least one wheel")
    return problems


# The wheel geometry, every wheel alike, is the robot's (the units: drivers.wheels.WheelUnits).
WheelConfig = Wheel


@dataclass(frozen=True, slots=True)
class BladeConfig:
    """The blade motor's drive: one more node on the bus, commanded in rpm."""

    node_id: int = param(ge=1, le=127, doc="CANopen node id of the blade drive")
    profile: str = param("cia402", choices=("cia402",), doc="the blade drive's profile")
    rpm: float = param(3000.0, gt=0, le=10_000, doc="blade motor speed when on")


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
    nodes: tuple[NodeWiring, ...] = param(
        default_factory=lambda: NOMINAL.drives,
        max_items=len(WHEEL_NAMES),
        doc="the wheel drives, one wheel or more each",
    )
    wheel: Wheel = param(default_factory=lambda: NOMINAL.wheel, doc="wheel radius, gear, encoder")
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
        others = {"controller heartbeat": self.controller_node_id}
        if self.blade is not None:
            others["blade"] = self.blade.node_id
        problems = wiring_problems(self.nodes, others)
        if problems:
            raise ValueError("\n".join(problems))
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

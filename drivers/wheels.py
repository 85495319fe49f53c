"""The wheels: which side each one is on, which way its motor turns it, and the units between
the ground and the motor (pure: no bus, no clock).

The one place of the wheel-side rule, which the drives' configuration checks, the drive set
applies to targets and feedback, the odometry sums by side and the drive emulators use for the
true wheel speeds:

- side: ``mower_base.robot.WHEEL_SIDES``, the wheel names the configuration allows;
- sign: a channel with ``invert`` (a motor mounted mirrored, as the right side's are in the
  shipped configuration) turns its wheel backwards for a positive motor speed, so wheel =
  -1 x motor, for the target, the velocity feedback and the encoder counts alike
  (:func:`channel_sign`);
- units (:class:`WheelUnits`): with wheel radius r, gear ratio g (motor revolutions per wheel
  revolution) and c encoder counts per motor revolution, a ground speed of v m/s is
  ``v / (2 pi r) * 60 * g`` motor rpm, and one count is ``2 pi r / (c g)`` metres of travel.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mower_base.robot import LEFT, RIGHT, WHEEL_NAMES, WHEEL_SIDES

if TYPE_CHECKING:  # the section's types, for annotations only (drive_config imports this)
    from drivers.drive_config import NodeConfig, WheelConfig

SIDES = (LEFT, RIGHT)


def wheel_side(wheel: str) -> str:
    """``left`` or ``right``: the side of a wheel of :data:`WHEEL_NAMES`."""
    try:
        return WHEEL_SIDES[wheel]
    except KeyError:
        raise ValueError(
            f"wheel {wheel!r} is on neither side (one of {', '.join(WHEEL_NAMES)})"
        ) from None


def channel_sign(invert: bool) -> float:
    """Wheel motion per unit of motor motion: -1.0 for an inverted channel, else 1.0."""
    return -1.0 if invert else 1.0


@dataclass(frozen=True, slots=True)
class WheelChannel:
    """One row of the wheel table: a drive channel, the wheel it turns, its side and sign."""

    wheel: str
    node_id: int
    channel: int
    side: str
    sign: float

    @classmethod
    def of(cls, wheel: str, node_id: int, channel: int, invert: bool) -> WheelChannel:
        return cls(wheel, node_id, channel, wheel_side(wheel), channel_sign(invert))


def wheel_table(nodes: Iterable[NodeConfig]) -> tuple[WheelChannel, ...]:
    """The wheel table of a ``drives`` section's nodes: node by node, channel by channel."""
    return tuple(
        WheelChannel.of(c.wheel, n.node_id, ch, c.invert)
        for n in nodes
        for ch, c in sorted(n.channels.items())
    )


def side_means(values: dict[str, list[float]]) -> tuple[float, float]:
    """The mean of each side's values, ``(left, right)``."""
    left, right = values[LEFT], values[RIGHT]
    return sum(left) / len(left), sum(right) / len(right)


@dataclass(frozen=True, slots=True)
class WheelUnits:
    """Ground <-> motor units of one wheel geometry (every wheel of the vehicle alike)."""

    radius_m: float
    gear_ratio: float
    counts_per_rev: int

    @classmethod
    def of(cls, wheel: WheelConfig) -> WheelUnits:
        """The units of a ``drives.wheel`` section."""
        return cls(wheel.radius_m, wheel.gear_ratio, wheel.counts_per_rev)

    def __post_init__(self) -> None:
        if not (self.radius_m > 0 and self.gear_ratio > 0 and self.counts_per_rev > 0):
            raise ValueError(
                "wheel radius, gear ratio and counts per revolution must be positive "
                f"(got {self.radius_m}, {self.gear_ratio}, {self.counts_per_rev})"
            )

    def mps_to_rpm(self, mps: float) -> float:
        """Wheel ground speed (m/s) -> motor speed (rpm)."""
        return mps / (2.0 * math.pi * self.radius_m) * 60.0 * self.gear_ratio

    def rpm_to_mps(self, rpm: float) -> float:
        """Motor speed (rpm) -> wheel ground speed (m/s)."""
        return rpm * self.mps_per_rpm

    @property
    def mps_per_rpm(self) -> float:
        """Wheel ground speed of one motor rpm (m/s)."""
        return 2.0 * math.pi * self.radius_m / 60.0 / self.gear_ratio

    @property
    def m_per_count(self) -> float:
        """Ground travel of one encoder count (m)."""
        return 2.0 * math.pi * self.radius_m / (self.counts_per_rev * self.gear_ratio)

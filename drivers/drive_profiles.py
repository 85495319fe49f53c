"""Drive profiles: where a drive keeps each channel's objects and in which units (pure data).

``zlac8015d``: one node, two motors on sub-indices 1 and 2 of 0x60FF/0x606C/0x6064/0x6083/
0x6084; target in rpm, actual velocity in 0.1 rpm, 4096 counts per revolution; acceleration
and deceleration are ramp times in ms (the vendor manual; the reference speed of that ramp time,
``accel_ref_rpm``, is an unverified assumption: check it against the vendor manual).

``cia402``: one motor per node, sub-index 0, in the standard's default units without a factor
group: velocity in encoder increments per second, acceleration in increments per second^2.

Each profile converts between motor rpm and its own object values (targets, actual velocity,
ramps) and names the sub-index of each channel; its PDO maps are :mod:`drivers.cia402.pdo`'s
for those sub-indices, so the controller, the emulated drives and the tests agree on them.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers import canopen_codec as co
from drivers.cia402 import pdo


@dataclass(frozen=True, slots=True)
class DriveProfile:
    name: str
    channels: tuple[int, ...]
    per_channel_subindex: bool  # True: channel n is sub-index n; False: sub-index 0
    target_units_per_rpm: float | None  # None: increments/s (counts_per_rev / 60 per rpm)
    actual_units_per_rpm: float | None
    counts_per_rev: int | None  # None: from configuration
    accel_is_time_ms: bool
    accel_ref_rpm: float = 1000.0  # time-based ramps: ms to go from 0 to this speed
    device_type: int = 0x00020192  # 0x1000: CiA 402 drive

    def subindex(self, channel: int) -> int:
        if channel not in self.channels:
            raise ValueError(f"profile {self.name} has no channel {channel}")
        return channel if self.per_channel_subindex else 0

    @property
    def subindices(self) -> tuple[int, ...]:
        """The sub-index of each channel, in channel order."""
        return tuple(self.subindex(c) for c in self.channels)

    def cpr(self, counts_per_rev: int | None) -> int:
        """Encoder counts per motor revolution: the profile's own, else ``counts_per_rev``."""
        if self.counts_per_rev is not None:
            return self.counts_per_rev
        if counts_per_rev is None:
            raise ValueError(f"profile {self.name} needs the encoder's counts per revolution")
        return counts_per_rev

    def target_scale(self, counts_per_rev: int) -> float:
        """Target-velocity units per motor rpm."""
        if self.target_units_per_rpm is not None:
            return self.target_units_per_rpm
        return self.cpr(counts_per_rev) / 60.0

    def actual_scale(self, counts_per_rev: int) -> float:
        """Velocity-actual units per motor rpm."""
        if self.actual_units_per_rpm is not None:
            return self.actual_units_per_rpm
        return self.cpr(counts_per_rev) / 60.0

    def target_value(self, rpm: float, counts_per_rev: int) -> int:
        """Target velocity (0x60FF) for ``rpm`` at the motor, within INTEGER32."""
        return co.clamp_int32(round(rpm * self.target_scale(counts_per_rev)))

    def target_rpm(self, value: int, counts_per_rev: int) -> float:
        """Motor rpm of a target velocity value (the drive's view of 0x60FF)."""
        return value / self.target_scale(counts_per_rev)

    def actual_value(self, rpm: float, counts_per_rev: int) -> int:
        """Velocity actual (0x606C) a drive reports at ``rpm``, as INTEGER32 shows it."""
        return co.wrap_int32(round(rpm * self.actual_scale(counts_per_rev)))

    def actual_rpm(self, value: int, counts_per_rev: int) -> float:
        """Motor rpm of a velocity actual value."""
        return value / self.actual_scale(counts_per_rev)

    def accel_value(self, rpm_per_s: float, counts_per_rev: int) -> int:
        """Object value (0x6083/0x6084) for a ramp of ``rpm_per_s`` at the motor."""
        if rpm_per_s <= 0:
            raise ValueError("acceleration must be positive")
        if self.accel_is_time_ms:
            return max(1, min(32767, round(1000.0 * self.accel_ref_rpm / rpm_per_s)))
        return max(1, round(rpm_per_s * self.cpr(counts_per_rev) / 60.0))

    def accel_rpm_per_s(self, value: int, counts_per_rev: int) -> float:
        """Inverse of :meth:`accel_value` (the emulator's view)."""
        if value <= 0:
            return float("inf")
        if self.accel_is_time_ms:
            return 1000.0 * self.accel_ref_rpm / value
        return value * 60.0 / self.cpr(counts_per_rev)

    # ------------------------------------------------------------ PDO maps

    def rpdo_maps(self) -> dict[int, co.PdoMap]:
        return pdo.rpdo_maps(self.subindices)

    def tpdo_maps(self) -> dict[int, co.PdoMap]:
        return pdo.tpdo_maps(self.subindices)


ZLAC8015D = DriveProfile(
    name="zlac8015d",
    channels=(1, 2),
    per_channel_subindex=True,
    target_units_per_rpm=1.0,
    actual_units_per_rpm=10.0,
    counts_per_rev=4096,
    accel_is_time_ms=True,
)

CIA402 = DriveProfile(
    name="cia402",
    channels=(1,),
    per_channel_subindex=False,
    target_units_per_rpm=None,
    actual_units_per_rpm=None,
    counts_per_rev=None,
    accel_is_time_ms=False,
)

PROFILES: dict[str, DriveProfile] = {p.name: p for p in (ZLAC8015D, CIA402)}


def get_profile(name: str) -> DriveProfile:
    try:
        return PROFILES[name]
    except KeyError as exc:
        raise ValueError(f"unknown drive profile {name!r}; known: {sorted(PROFILES)}") from exc

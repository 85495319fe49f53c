"""What the drive set knows of one drive node, and how each decoded frame changes it (pure).

:class:`DriveNode` is fed frames by kind (heartbeat, EMCY, TPDO) with their receive time and
keeps the node's NMT state, heartbeat supervision, statusword, last EMCY, the raw feedback of
each channel and counters (``frames`` by kind, ``errors`` by what went wrong). It turns that
feedback into :class:`mower_base.messages.WheelState` with the wheel table's signs and the
units (:mod:`drivers.wheels`, :mod:`drivers.drive_profiles`).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field

from drivers import canopen_codec as co
from drivers.cia402.heartbeat import HeartbeatWatch
from drivers.cia402.pdo import FEEDBACK_OBJECTS
from drivers.cia402.state_machine import EnableWalk, StatusTracker
from drivers.drive_profiles import DriveProfile
from drivers.wheels import WheelChannel, WheelUnits
from mower_base.messages import WheelState

log = logging.getLogger(__name__)


@dataclass
class DriveNode:
    node_id: int
    profile: DriveProfile
    channels: tuple[WheelChannel, ...]  # the wheels it turns (none for the blade's drive)
    heartbeat: HeartbeatWatch
    blade: bool = False  # the blade motor's drive: commanded in rpm, moves no wheel
    rpdo_maps: dict[int, co.PdoMap] = field(init=False)
    tpdo_maps: dict[int, co.PdoMap] = field(init=False)
    alive: bool = False  # heard from since the last discovery
    nmt_state: co.NmtState | None = None
    status: StatusTracker = field(default_factory=StatusTracker)
    last_emcy: co.Emcy | None = None
    last_emcy_s: float | None = None
    rebooted: bool = False
    frames: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    velocity_raw: dict[int, int] = field(default_factory=dict)  # by sub-index
    position_raw: dict[int, int] = field(default_factory=dict)
    fresh: bool = False  # feedback arrived since the last wheel_states()
    last_feedback_s: float | None = None
    last_cw: int = 0
    enable: EnableWalk = field(default_factory=EnableWalk)
    _wheels: tuple[tuple[WheelChannel, int], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rpdo_maps = self.profile.rpdo_maps()
        self.tpdo_maps = self.profile.tpdo_maps()
        self._wheels = tuple((c, self.profile.subindex(c.channel)) for c in self.channels)

    @property
    def statusword(self) -> int | None:
        return self.status.statusword

    @property
    def state(self) -> co.Cia402State:
        return self.status.state

    @property
    def fault(self) -> bool:
        return self.status.fault

    # ------------------------------------------------------------ frames

    def on_heartbeat(self, state: co.NmtState, now: float, running: bool) -> None:
        """A heartbeat (or boot-up) at ``now``; ``running``: the drive set had started it."""
        self.alive = True
        if state == co.NmtState.BOOTUP:
            self.errors["bootups"] += 1
            if running:
                self.rebooted = True
                log.error("drive node %d rebooted while running (configuration lost)", self.node_id)
            self.nmt_state = co.NmtState.PRE_OPERATIONAL
        else:
            self.nmt_state = state
        if self.heartbeat.heard(now):
            self.errors["heartbeat_recovered"] += 1
            log.warning("drive node %d heartbeat back", self.node_id)

    def on_emcy(self, emcy: co.Emcy, now: float) -> None:
        self.last_emcy = emcy
        self.last_emcy_s = now
        if emcy.is_reset:
            self.errors["emcy_reset"] += 1
            log.info("drive node %d: EMCY error reset", self.node_id)
        else:
            self.errors["emcy"] += 1
            log.warning(
                "drive node %d: EMCY 0x%04X (%s), register 0x%02X",
                self.node_id,
                emcy.error_code,
                co.emcy_name(emcy.error_code),
                emcy.error_register,
            )

    def on_tpdo(self, number: int, data: bytes, now: float) -> None:
        """Apply TPDO ``number`` (FrameError when it does not fit its map); a TPDO with wheel
        feedback (velocity or position, not a bare statusword) refreshes the feedback time."""
        pdo_map = self.tpdo_maps.get(number)
        if pdo_map is None:
            self.errors["unmapped_pdo"] += 1
            return
        wheel = False
        for entry, value in zip(pdo_map, co.unpack_pdo(pdo_map, data), strict=True):
            if entry.index == co.OD_STATUSWORD:
                if self.status.update(value):
                    self.errors["faults"] += 1
                    log.error(
                        "drive node %d: fault bit set (statusword 0x%04X)", self.node_id, value
                    )
            elif entry.index == co.OD_VELOCITY_ACTUAL:
                self.velocity_raw[entry.subindex] = value
                self.fresh = True
            elif entry.index == co.OD_POSITION_ACTUAL:
                self.position_raw[entry.subindex] = value
                self.fresh = True
            wheel = wheel or entry.index in FEEDBACK_OBJECTS
        if wheel:
            self.last_feedback_s = now

    def feedback_age_s(self, now: float) -> float:
        return now - self.last_feedback_s if self.last_feedback_s is not None else float("inf")

    # ------------------------------------------------------------ feedback out

    def wheel_states(self, now: float, units: WheelUnits) -> list[WheelState]:
        """The wheels' feedback that arrived since the last call ([] when none did)."""
        if not self.fresh:
            return []
        self.fresh = False
        cpr = units.counts_per_rev
        out = []
        for c, sub in self._wheels:
            rpm = self.profile.actual_rpm(self.velocity_raw.get(sub, 0), cpr)
            out.append(
                WheelState(
                    stamp_s=now,
                    wheel=c.wheel,
                    velocity_mps=c.sign * units.rpm_to_mps(rpm),
                    position_counts=co.wrap_int32(int(c.sign) * self.position_raw.get(sub, 0)),
                    node_id=self.node_id,
                    channel=c.channel,
                )
            )
        return out

"""CANopen CiA 402 wheel drives on a python-can bus: start-up, cyclic commands, feedback, health.

``DriveSet.from_config(cfg, bus)`` takes the ``drives`` configuration section duck-typed (this
package never imports ``mower_ctl.config``). The loop calls ``command(left_mps, right_mps)``
and ``poll(now)`` every tick; ``poll`` drains the bus without blocking, tracks heartbeats,
EMCY and statuswords, sends the controller's own heartbeat, and returns the wheels' feedback.
Only ``start()`` and ``sdo_read``/``sdo_write`` block, each bounded by a timeout.

Waiting is injectable: ``sleep(dt)`` is called while blocking calls wait, so lockstep tests
pass a function that advances the simulated drives and the simulated clock (nothing mocked:
the frames still cross a python-can bus). Without it, waits block in ``bus.recv(timeout)``.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import can

from drivers import canopen_codec as co
from drivers.canbus import to_message
from drivers.drive_profiles import DriveProfile, get_profile
from mower_base.messages import DriveNodeHealth, DrivesHealth, WheelState

log = logging.getLogger(__name__)

_INT32_MIN, _INT32_MAX = -(1 << 31), (1 << 31) - 1
_WAIT_STEP_S = 0.001
_PROBE_PERIOD_S = 0.1


def wrap_int32(value: int) -> int:
    return ((value + (1 << 31)) % (1 << 32)) - (1 << 31)


class DriveError(RuntimeError):
    """A drive that cannot be brought up or commanded; the message names the node."""


class DriveStartError(DriveError):
    """A node that never booted, or whose enable sequence / mode switch timed out."""


@dataclass(frozen=True, slots=True)
class _Channel:
    node_id: int
    channel: int
    subindex: int
    wheel: str
    side: str  # left | right
    sign: float  # -1 when inverted


@dataclass
class _Node:
    node_id: int
    profile: DriveProfile
    channels: list[_Channel]
    rpdo_maps: dict[int, co.PdoMap]
    tpdo_maps: dict[int, co.PdoMap]
    alive: bool = False
    nmt_state: co.NmtState | None = None
    last_heartbeat_s: float | None = None
    heartbeat_lost: bool = False
    heartbeat_lost_at_s: float | None = None
    statusword: int | None = None
    last_emcy: co.Emcy | None = None
    last_emcy_s: float | None = None
    rebooted: bool = False
    frames: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    velocity_raw: dict[int, int] = field(default_factory=dict)
    position_raw: dict[int, int] = field(default_factory=dict)
    fresh: bool = False
    last_feedback_s: float | None = None
    last_cw: int = 0
    enable_sent_for: int | None = None
    enable_sent_s: float = -math.inf

    @property
    def state(self) -> co.Cia402State:
        return (
            co.cia402_state(self.statusword)
            if self.statusword is not None
            else co.Cia402State.UNKNOWN
        )

    @property
    def fault(self) -> bool:
        return self.statusword is not None and co.statusword_has_fault(self.statusword)


BLADE = "blade"  # the channel name of the blade motor: commanded in rpm, moves no wheel
BLADE_RAMP_RPM_PER_S = 3000.0  # spin-up and braking of the blade motor


def _side(wheel: str) -> str:
    if wheel == BLADE:
        return BLADE
    if wheel.endswith("_left") or wheel == "left":
        return "left"
    if wheel.endswith("_right") or wheel == "right":
        return "right"
    raise ValueError(f"wheel {wheel!r} is on neither side (name must end in _left or _right)")


class DriveSet:
    """The wheel drives of one vehicle (any mix of ``zlac8015d`` and ``cia402`` nodes)."""

    def __init__(
        self,
        bus: can.BusABC,
        nodes: Iterable[tuple[int, str, dict[int, tuple[str, bool]]]],
        *,
        radius_m: float,
        gear_ratio: float,
        counts_per_rev: int,
        accel_mps2: float,
        decel_mps2: float,
        controller_heartbeat_ms: int = 100,
        drive_heartbeat_timeout_ms: int = 500,
        drive_heartbeat_ms: int = 100,
        consumer_heartbeat_ms: int = 300,
        controller_node_id: int = 127,
        feedback_period_ms: int = 20,
        sdo_timeout_ms: int = 200,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        self.bus = bus
        self.radius_m = radius_m
        self.gear_ratio = gear_ratio
        self.counts_per_rev = counts_per_rev
        self.accel_mps2 = accel_mps2
        self.decel_mps2 = decel_mps2
        self.controller_heartbeat_s = controller_heartbeat_ms / 1000.0
        self.drive_heartbeat_timeout_s = drive_heartbeat_timeout_ms / 1000.0
        self.drive_heartbeat_ms = drive_heartbeat_ms
        self.consumer_heartbeat_ms = consumer_heartbeat_ms
        self.controller_node_id = controller_node_id
        self.feedback_period_ms = feedback_period_ms
        self.sdo_timeout_s = sdo_timeout_ms / 1000.0
        self.clock = clock
        self._sleep = sleep
        self.nodes: dict[int, _Node] = {}
        for node_id, profile_name, channels in nodes:
            profile = get_profile(profile_name)
            chans = [
                _Channel(
                    node_id, ch, profile.subindex(ch), wheel, _side(wheel), -1.0 if inv else 1.0
                )
                for ch, (wheel, inv) in sorted(channels.items())
            ]
            self.nodes[node_id] = _Node(
                node_id, profile, chans, profile.rpdo_maps(), profile.tpdo_maps()
            )
        self._tpdo_ids: dict[int, tuple[_Node, int]] = {
            co.tpdo_cob_id(p, n.node_id): (n, p) for n in self.nodes.values() for p in n.tpdo_maps
        }
        self.counters: Counter[str] = Counter()
        self.started = False
        self._heartbeat_on = False
        self._next_heartbeat_s = 0.0
        self._want_enabled = False
        self._holding = False  # every node enabled and told nothing since: leaving is a fault
        self._holding_since_s: float | None = None  # the first poll's time once holding
        self._last_command: tuple[float, float] = (0.0, 0.0)
        self._blade_rpm = 0.0
        self._started_at = 0.0

    @classmethod
    def from_config(
        cls,
        cfg: Any,
        bus: can.BusABC,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> DriveSet:
        """Build from the ``drives`` configuration section (read duck-typed)."""
        timeout_ms = cfg.drive_heartbeat_timeout_ms
        hb_ms = getattr(cfg, "drive_heartbeat_ms", None) or max(10, timeout_ms // 5)
        consumer_ms = getattr(cfg, "consumer_heartbeat_ms", None) or 3 * cfg.controller_heartbeat_ms
        nodes = [
            (
                n.node_id,
                n.profile,
                {
                    int(ch): (c.wheel, bool(getattr(c, "invert", False)))
                    for ch, c in n.channels.items()
                },
            )
            for n in cfg.nodes
        ]
        blade = getattr(cfg, "blade", None)
        if blade is not None:
            nodes.append((blade.node_id, blade.profile, {1: (BLADE, False)}))
        return cls(
            bus,
            nodes,
            radius_m=cfg.wheel.radius_m,
            gear_ratio=cfg.wheel.gear_ratio,
            counts_per_rev=cfg.wheel.counts_per_rev,
            accel_mps2=cfg.accel_mps2,
            decel_mps2=cfg.decel_mps2,
            controller_heartbeat_ms=cfg.controller_heartbeat_ms,
            drive_heartbeat_timeout_ms=timeout_ms,
            drive_heartbeat_ms=hb_ms,
            consumer_heartbeat_ms=consumer_ms,
            controller_node_id=getattr(cfg, "controller_node_id", 127),
            feedback_period_ms=getattr(cfg, "feedback_period_ms", 20),
            sdo_timeout_ms=getattr(cfg, "sdo_timeout_ms", 200),
            clock=clock,
            sleep=sleep,
        )

    # ------------------------------------------------------------ unit conversion

    def mps_to_rpm(self, mps: float) -> float:
        """Wheel ground speed -> motor rpm."""
        return mps / (2.0 * math.pi * self.radius_m) * 60.0 * self.gear_ratio

    def rpm_to_mps(self, rpm: float) -> float:
        return rpm / self.gear_ratio / 60.0 * 2.0 * math.pi * self.radius_m

    # ------------------------------------------------------------ transmit

    def _send(self, frame: co.CanFrame) -> bool:
        try:
            self.bus.send(to_message(frame))
        except can.CanError as exc:
            self.counters["tx_errors"] += 1
            log.warning("CAN send of 0x%03X failed: %s", frame.can_id, exc)
            return False
        self.counters["tx_frames"] += 1
        return True

    def _send_controlword(self, node: _Node, cw: int) -> None:
        data = co.pack_pdo(node.rpdo_maps[1], (cw,))
        node.last_cw = cw
        self._send(co.CanFrame(co.rpdo_cob_id(1, node.node_id), data))

    def _send_targets(self, node: _Node, left_mps: float, right_mps: float) -> None:
        scale = node.profile.target_scale(self.counts_per_rev)
        by_ch = {c.channel: c for c in node.channels}
        values = []
        for ch in node.profile.channels:
            c = by_ch.get(ch)
            if c is None:
                values.append(0)
                continue
            if c.side == BLADE:
                rpm = self._blade_rpm
            else:
                rpm = self.mps_to_rpm(left_mps if c.side == "left" else right_mps)
            units = round(rpm * c.sign * scale)
            values.append(max(_INT32_MIN, min(_INT32_MAX, units)))
        data = co.pack_pdo(node.rpdo_maps[2], values)
        self._send(co.CanFrame(co.rpdo_cob_id(2, node.node_id), data))

    def _tick_heartbeat(self, now: float) -> None:
        if not self._heartbeat_on or now < self._next_heartbeat_s:
            return
        self._send(co.encode_heartbeat(self.controller_node_id, co.NmtState.OPERATIONAL))
        self.counters["heartbeats_tx"] += 1
        self._next_heartbeat_s = max(self._next_heartbeat_s + self.controller_heartbeat_s, now)

    # ------------------------------------------------------------ receive

    def _handle(self, msg: can.Message, now: float) -> None:
        self.counters["frames_rx"] += 1
        if msg.is_error_frame:
            self.counters["error_frames"] += 1
            return
        if msg.is_remote_frame or msg.is_extended_id:
            self.counters["ignored_frames"] += 1
            return
        data = bytes(msg.data)
        kind, node_id = co.classify(msg.arbitration_id)
        node = self.nodes.get(node_id)
        if node is None:
            if kind in ("nmt", "sync") or node_id == self.controller_node_id:
                self.counters["other_frames"] += 1
            else:
                self.counters["unknown_node"] += 1
            return
        node.frames[kind] += 1
        try:
            if kind == "heartbeat":
                self._on_heartbeat(node, co.decode_heartbeat(data), now)
            elif kind == "emcy":
                self._on_emcy(node, co.decode_emcy(data), now)
            elif kind.startswith("tpdo"):
                if self._on_tpdo(node, int(kind[4]), data):
                    node.last_feedback_s = now  # wheel feedback, not a bare statusword
            elif kind == "sdo_tx":
                node.alive = True
                self.counters["sdo_unexpected"] += 1
            else:
                self.counters["other_frames"] += 1
        except co.FrameError as exc:
            node.errors["malformed"] += 1
            self.counters["malformed"] += 1
            log.debug("node %d: malformed %s frame %s: %s", node.node_id, kind, data.hex(), exc)

    def _on_heartbeat(self, node: _Node, state: co.NmtState, now: float) -> None:
        node.alive = True
        if state == co.NmtState.BOOTUP:
            node.errors["bootups"] += 1
            if self.started:
                node.rebooted = True
                log.error("drive node %d rebooted while running (configuration lost)", node.node_id)
            node.nmt_state = co.NmtState.PRE_OPERATIONAL
        else:
            node.nmt_state = state
        node.last_heartbeat_s = now
        if node.heartbeat_lost:
            node.heartbeat_lost = False
            node.errors["heartbeat_recovered"] += 1
            log.warning("drive node %d heartbeat back", node.node_id)

    def _on_emcy(self, node: _Node, emcy: co.Emcy, now: float) -> None:
        node.last_emcy = emcy
        node.last_emcy_s = now
        if emcy.is_reset:
            node.errors["emcy_reset"] += 1
            log.info("drive node %d: EMCY error reset", node.node_id)
        else:
            node.errors["emcy"] += 1
            log.warning(
                "drive node %d: EMCY 0x%04X (%s), register 0x%02X",
                node.node_id,
                emcy.error_code,
                co.emcy_name(emcy.error_code),
                emcy.error_register,
            )

    def _on_tpdo(self, node: _Node, number: int, data: bytes) -> bool:
        """Apply one TPDO; True when it carried wheel feedback (velocity or position)."""
        pdo_map = node.tpdo_maps.get(number)
        if pdo_map is None:
            node.errors["unmapped_pdo"] += 1
            return False
        wheel = False
        values = co.unpack_pdo(pdo_map, data)
        for entry, value in zip(pdo_map, values, strict=True):
            if entry.index == co.OD_STATUSWORD:
                old_fault = node.fault
                node.statusword = value
                if node.fault and not old_fault:
                    node.errors["faults"] += 1
                    log.error(
                        "drive node %d: fault bit set (statusword 0x%04X)", node.node_id, value
                    )
            elif entry.index == co.OD_VELOCITY_ACTUAL:
                node.velocity_raw[entry.subindex] = value
                node.fresh = True
            elif entry.index == co.OD_POSITION_ACTUAL:
                node.position_raw[entry.subindex] = value
                node.fresh = True
            wheel = wheel or entry.index in (co.OD_VELOCITY_ACTUAL, co.OD_POSITION_ACTUAL)
        return wheel

    def _drain(self, now: float) -> None:
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanError as exc:  # e.g. the interface went down: counted, not raised
                self.counters["rx_errors"] += 1
                log.warning("CAN receive failed: %s", exc)
                return
            if msg is None:
                return
            self._handle(msg, now)

    # ------------------------------------------------------------ the loop's API

    def command(self, left_mps: float, right_mps: float, blade_rpm: float = 0.0) -> None:
        """Send both sides' target speeds and the blade's (one RPDO per node); NaN/inf -> 0."""
        if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
            self.counters["nonfinite_commands"] += 1
            left_mps = right_mps = 0.0
        if not math.isfinite(blade_rpm):
            self.counters["nonfinite_commands"] += 1
            blade_rpm = 0.0
        if not self.started:
            self.counters["commands_not_started"] += 1
            return
        self._last_command = (left_mps, right_mps)
        self._blade_rpm = blade_rpm
        for node in self.nodes.values():
            self._send_targets(node, left_mps, right_mps)

    def poll(self, now: float) -> list[WheelState]:
        """Drain the bus without blocking; return feedback that arrived since the last poll."""
        self._drain(now)
        self._tick_heartbeat(now)
        out: list[WheelState] = []
        if self._holding and self._holding_since_s is None:
            self._holding_since_s = now  # on the caller's clock, as health() is asked
        if self._want_enabled and all(
            n.state == co.Cia402State.OPERATION_ENABLED for n in self.nodes.values()
        ):
            self._want_enabled = False  # enabled once; never re-enable by itself later
            self._holding, self._holding_since_s = True, now
        for node in self.nodes.values():
            self._check_heartbeat(node, now)
            if self._want_enabled:
                self._advance_enable(node, now)
            if not node.fresh:
                continue
            node.fresh = False
            vscale = node.profile.actual_scale(self.counts_per_rev)
            for c in node.channels:
                if c.side == BLADE:
                    continue  # not a wheel: no WheelState, no odometry
                raw_v = node.velocity_raw.get(c.subindex, 0)
                raw_p = node.position_raw.get(c.subindex, 0)
                out.append(
                    WheelState(
                        stamp_s=now,
                        wheel=c.wheel,
                        velocity_mps=c.sign * self.rpm_to_mps(raw_v / vscale),
                        position_counts=wrap_int32(int(c.sign) * raw_p),
                        node_id=node.node_id,
                        channel=c.channel,
                    )
                )
        return out

    def tick(self, now: float) -> None:
        """Send the controller heartbeat if due (``poll`` does this too)."""
        self._tick_heartbeat(now)

    def keep_alive(self) -> None:
        """The controller heartbeat if due by the drive set's own clock (the loop calls this
        between its tasks): alive means the loop makes progress, not that a thread runs."""
        self._tick_heartbeat(self.clock())

    def _check_heartbeat(self, node: _Node, now: float) -> None:
        if not self.started or node.heartbeat_lost:
            return
        ref = node.last_heartbeat_s if node.last_heartbeat_s is not None else self._started_at
        if now - ref > self.drive_heartbeat_timeout_s:
            node.heartbeat_lost = True
            node.heartbeat_lost_at_s = now
            node.errors["heartbeat_lost"] += 1
            log.error(
                "drive node %d: no heartbeat for %.0f ms (timeout %.0f ms)",
                node.node_id,
                (now - ref) * 1000.0,
                self.drive_heartbeat_timeout_s * 1000.0,
            )

    def _advance_enable(self, node: _Node, now: float) -> None:
        """Non-blocking 0x06/0x07/0x0F walk: one step per new statusword (resent after 100 ms)."""
        S = co.Cia402State
        state = node.state
        cw = {
            S.SWITCH_ON_DISABLED: co.Controlword.SHUTDOWN,
            S.READY_TO_SWITCH_ON: co.Controlword.SWITCH_ON,
            S.SWITCHED_ON: co.Controlword.ENABLE_OPERATION,
            S.QUICK_STOP_ACTIVE: co.Controlword.ENABLE_OPERATION,
        }.get(state)
        if cw is None:
            return
        if node.enable_sent_for == node.statusword and now - node.enable_sent_s < 0.1:
            return
        node.enable_sent_for = node.statusword
        node.enable_sent_s = now
        self._send_controlword(node, int(cw))

    def enable(self) -> None:
        """Re-enable the drives without blocking (after a quick stop or a fault reset)."""
        for node in self.nodes.values():
            node.enable_sent_for = None
            self._send_targets(node, 0.0, 0.0)
        self._want_enabled = True
        self._holding = False

    def quick_stop(self) -> None:
        """Controlword quick stop to every drive (they ramp down with their quick-stop decel)."""
        self._want_enabled = self._holding = False
        for node in self.nodes.values():
            self._send_controlword(node, int(co.Controlword.QUICK_STOP))
        self.counters["quick_stops"] += 1

    def reset_fault(self) -> None:
        """Zero targets, then a rising edge of controlword bit 7; call ``enable()`` after."""
        self._want_enabled = self._holding = False
        for node in self.nodes.values():
            self._send_targets(node, 0.0, 0.0)
            if node.last_cw & 0x80:
                self._send_controlword(node, 0)
            self._send_controlword(node, int(co.Controlword.FAULT_RESET))
        self.counters["fault_resets"] += 1

    def stop(self) -> None:
        """Zero targets, disable (shutdown), NMT stop; then our heartbeat ends: the bus is quiet."""
        self._want_enabled = self._holding = False
        for node in self.nodes.values():
            self._send_targets(node, 0.0, 0.0)
            self._send_controlword(node, int(co.Controlword.SHUTDOWN))
            self._send(co.encode_nmt(co.NmtCommand.STOP, node.node_id))
        self.started = False
        self._heartbeat_on = False

    def _dropout_reason(self, n: _Node, now: float, fb_age_s: float) -> str:
        """Why a node that was enabled (and told nothing since) no longer runs, or ""."""
        if not self._holding:
            return ""
        if n.rebooted:
            return "rebooted"
        if n.nmt_state != co.NmtState.OPERATIONAL:
            return f"nmt {n.nmt_state.name.lower() if n.nmt_state is not None else 'unknown'}"
        if n.statusword is not None and n.state != co.Cia402State.OPERATION_ENABLED:
            return n.state.name.lower()
        timeout = self.drive_heartbeat_timeout_s
        if n.last_feedback_s is not None and fb_age_s > timeout:
            return f"no feedback for {1e3 * fb_age_s:.0f} ms"
        since = self._holding_since_s
        if n.last_feedback_s is None and since is not None and now - since > timeout:
            return f"no feedback in the {1e3 * (now - since):.0f} ms since enabled"
        return ""

    def health(self, now: float | None = None) -> DrivesHealth:
        now = self.clock() if now is None else now
        nodes = []
        for n in self.nodes.values():
            age = now - n.last_heartbeat_s if n.last_heartbeat_s is not None else math.inf
            fb_age = now - n.last_feedback_s if n.last_feedback_s is not None else math.inf
            reason = self._dropout_reason(n, now, fb_age)
            ok = (
                self.started
                and not n.heartbeat_lost
                and fb_age <= self.drive_heartbeat_timeout_s
                and not n.fault
                and not n.rebooted
                and n.state == co.Cia402State.OPERATION_ENABLED
                and n.nmt_state == co.NmtState.OPERATIONAL
            )
            nodes.append(
                DriveNodeHealth(
                    node_id=n.node_id,
                    profile=n.profile.name,
                    ok=ok,
                    nmt_state=n.nmt_state.name if n.nmt_state is not None else "UNKNOWN",
                    cia402_state=n.state.name,
                    statusword=n.statusword if n.statusword is not None else -1,
                    fault=n.fault,
                    dropped_out=bool(reason),
                    dropout_reason=reason,
                    heartbeat_age_s=age,
                    heartbeat_lost=n.heartbeat_lost,
                    feedback_age_s=fb_age,
                    last_emcy_code=n.last_emcy.error_code if n.last_emcy else None,
                    last_emcy_register=n.last_emcy.error_register if n.last_emcy else None,
                    last_emcy_name=co.emcy_name(n.last_emcy.error_code) if n.last_emcy else "",
                    frames=dict(n.frames),
                    errors=dict(n.errors),
                )
            )
        bad = [h for h in nodes if not h.ok]
        detail = "; ".join(
            f"node {h.node_id}: {h.cia402_state} nmt {h.nmt_state}"
            + (" heartbeat lost" if h.heartbeat_lost else "")
            + (" (left operation enabled by itself)" if h.dropped_out else "")
            + (" feedback stale" if h.feedback_age_s > self.drive_heartbeat_timeout_s else "")
            + (f" EMCY 0x{h.last_emcy_code:04X}" if h.last_emcy_code else "")
            for h in bad
        )
        return DrivesHealth(
            stamp_s=now, ok=not bad, nodes=tuple(nodes), counters=dict(self.counters), detail=detail
        )

    # ------------------------------------------------------------ blocking helpers

    def _wait(self, deadline: float, done: Callable[[], bool]) -> bool:
        """Process frames until ``done()`` or the deadline; keep our heartbeat going."""
        while True:
            now = self.clock()
            self._drain(now)
            self._tick_heartbeat(now)
            if done():
                return True
            if now >= deadline:
                return False
            if self._sleep is not None:
                self._sleep(_WAIT_STEP_S)
            else:
                msg = self.bus.recv(timeout=min(0.005, max(0.0, deadline - now)))
                if msg is not None:
                    self._handle(msg, self.clock())

    def _sdo(
        self,
        node_id: int,
        request: co.CanFrame,
        index: int,
        sub: int,
        timeout_s: float | None = None,
    ) -> co.SdoMessage:
        timeout_s = self.sdo_timeout_s if timeout_s is None else timeout_s
        deadline = self.clock() + timeout_s
        response: list[co.SdoMessage] = []
        rx_id = co.cob_id(co.SDO_TX_BASE, node_id)
        node = self.nodes.get(node_id)

        self._send(request)
        while True:
            now = self.clock()
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                self._tick_heartbeat(now)
                if now >= deadline:
                    break
                if self._sleep is not None:
                    self._sleep(_WAIT_STEP_S)
                    continue
                msg = self.bus.recv(timeout=min(0.005, max(0.0, deadline - now)))
                if msg is None:
                    continue
            if msg.arbitration_id != rx_id or msg.is_extended_id or msg.is_remote_frame:
                self._handle(msg, now)
                continue
            self.counters["frames_rx"] += 1
            if node is not None:
                node.frames["sdo_tx"] += 1
                node.alive = True
            try:
                resp = co.decode_sdo_response(bytes(msg.data))
            except co.FrameError as exc:
                raise co.SdoError(node_id, index, sub, f"bad SDO response: {exc}") from exc
            if (resp.index, resp.subindex) != (index, sub):
                self.counters["sdo_unexpected"] += 1
                continue  # a stale answer (e.g. to a discovery probe)
            response.append(resp)
            break
        if not response:
            self.counters["sdo_timeouts"] += 1
            raise co.SdoTimeoutError(
                node_id, index, sub, f"no SDO response within {timeout_s * 1000:.0f} ms"
            )
        resp = response[0]
        if resp.kind == co.SdoKind.ABORT:
            self.counters["sdo_aborts"] += 1
            raise co.SdoAbortError(node_id, index, sub, resp.abort_code)
        return resp

    def sdo_read(
        self,
        node_id: int,
        index: int,
        subindex: int = 0,
        *,
        signed: bool = False,
        timeout_s: float | None = None,
    ) -> int:
        """Expedited upload; SdoAbortError / SdoTimeoutError name the node and the object."""
        req = co.encode_sdo_upload_request(node_id, index, subindex)
        resp = self._sdo(node_id, req, index, subindex, timeout_s)
        if resp.kind != co.SdoKind.UPLOAD:
            raise co.SdoError(node_id, index, subindex, f"unexpected {resp.kind.name} response")
        return co.decode_value(resp.data, signed)

    def sdo_write(
        self,
        node_id: int,
        index: int,
        subindex: int,
        value: int,
        size: int,
        *,
        signed: bool = False,
        timeout_s: float | None = None,
    ) -> None:
        """Expedited download of ``size`` bytes."""
        req = co.encode_sdo_download_request(
            node_id, index, subindex, co.encode_value(value, size, signed)
        )
        resp = self._sdo(node_id, req, index, subindex, timeout_s)
        if resp.kind != co.SdoKind.DOWNLOAD:
            raise co.SdoError(node_id, index, subindex, f"unexpected {resp.kind.name} response")

    # ------------------------------------------------------------ start-up

    def start(self, timeout_s: float = 5.0) -> None:
        """Bring every node to OPERATIONAL + operation enabled in profile velocity mode.

        Raises DriveStartError (naming the nodes) if one never boots or a step times out,
        SdoAbortError / SdoTimeoutError if its configuration is refused.
        """
        deadline = self.clock() + timeout_s
        self.started = False
        self._heartbeat_on = True
        self._next_heartbeat_s = self.clock()
        for n in self.nodes.values():
            n.rebooted = False
            n.heartbeat_lost = False
            n.last_feedback_s = None
        try:
            self._start(deadline, timeout_s)
        except (DriveError, co.SdoError):
            self._heartbeat_on = False  # a failed start leaves the bus quiet
            raise
        self._started_at = self.clock()
        self.started = True
        self._want_enabled = False
        self._holding, self._holding_since_s = True, None
        log.info("drives %s started", sorted(self.nodes))

    def _start(self, deadline: float, timeout_s: float) -> None:
        self._discover(deadline, timeout_s)
        for node in self.nodes.values():
            self._send(co.encode_nmt(co.NmtCommand.PRE_OPERATIONAL, node.node_id))
            self._configure(node)
        for node in self.nodes.values():
            self._send(co.encode_nmt(co.NmtCommand.START, node.node_id))
            node.nmt_state = co.NmtState.OPERATIONAL
        for node in self.nodes.values():
            self._enable_blocking(node, deadline)
        for node in self.nodes.values():
            self._wait_mode(node, deadline)

    def _discover(self, deadline: float, timeout_s: float) -> None:
        next_probe = dict.fromkeys(self.nodes, self.clock())

        def probe_and_check() -> bool:
            now = self.clock()
            missing = [n for n in self.nodes.values() if not n.alive]
            for n in missing:
                if now >= next_probe[n.node_id]:
                    self._send(co.encode_sdo_upload_request(n.node_id, co.OD_DEVICE_TYPE, 0))
                    next_probe[n.node_id] = now + _PROBE_PERIOD_S
            return not missing

        for n in self.nodes.values():
            n.alive = False
        if not self._wait(deadline, probe_and_check):
            missing = sorted(n.node_id for n in self.nodes.values() if not n.alive)
            raise DriveStartError(
                f"drive node(s) {missing} did not boot within {timeout_s:.2f} s "
                "(no boot-up, heartbeat or SDO answer)"
            )

    def _configure(self, node: _Node) -> None:
        """SDO configuration in PRE-OPERATIONAL (CiA 301 PDO mapping procedure)."""
        n = node.node_id
        w = self.sdo_write
        w(n, co.OD_PRODUCER_HEARTBEAT, 0, self.drive_heartbeat_ms, 2)
        w(
            n,
            co.OD_CONSUMER_HEARTBEAT,
            1,
            (self.controller_node_id << 16) | self.consumer_heartbeat_ms,
            4,
        )
        w(n, co.OD_ABORT_CONNECTION, 0, co.ABORT_CONNECTION_QUICK_STOP, 2, signed=True)
        w(n, co.OD_MODES, 0, co.MODE_PROFILE_VELOCITY, 1, signed=True)
        if any(c.side == BLADE for c in node.channels):  # the blade ramps in rpm/s
            accel_rpm_s = decel_rpm_s = BLADE_RAMP_RPM_PER_S
        else:
            accel_rpm_s = self.mps_to_rpm(self.accel_mps2)
            decel_rpm_s = self.mps_to_rpm(self.decel_mps2)
        accel = node.profile.accel_value(accel_rpm_s, self.counts_per_rev)
        decel = node.profile.accel_value(decel_rpm_s, self.counts_per_rev)
        for ch in node.profile.channels:
            sub = node.profile.subindex(ch)
            w(n, co.OD_PROFILE_ACCEL, sub, accel, 4)
            w(n, co.OD_PROFILE_DECEL, sub, decel, 4)
            w(n, co.OD_TARGET_VELOCITY, sub, 0, 4, signed=True)
        for number in range(1, 5):
            self._map_pdo(node, rx=True, number=number, pdo_map=node.rpdo_maps.get(number))
            self._map_pdo(node, rx=False, number=number, pdo_map=node.tpdo_maps.get(number))

    def _map_pdo(self, node: _Node, *, rx: bool, number: int, pdo_map: co.PdoMap | None) -> None:
        n = node.node_id
        comm = (co.OD_RPDO_COMM if rx else co.OD_TPDO_COMM) + number - 1
        mapping = (co.OD_RPDO_MAP if rx else co.OD_TPDO_MAP) + number - 1
        cob = co.rpdo_cob_id(number, n) if rx else co.tpdo_cob_id(number, n)
        self.sdo_write(n, comm, 1, cob | co.PDO_COB_INVALID, 4)
        if not pdo_map:
            return
        self.sdo_write(n, mapping, 0, 0, 1)
        for s, entry in enumerate(pdo_map, start=1):
            self.sdo_write(n, mapping, s, entry.mapping_value, 4)
        self.sdo_write(n, mapping, 0, len(pdo_map), 1)
        self.sdo_write(n, comm, 2, 255, 1)
        if not rx:
            self.sdo_write(n, comm, 5, self.feedback_period_ms, 2)
        self.sdo_write(n, comm, 1, cob, 4)

    def _read_status(self, node: _Node) -> int:
        sw = self.sdo_read(node.node_id, co.OD_STATUSWORD, 0)
        node.statusword = sw
        return sw

    def _enable_blocking(self, node: _Node, deadline: float) -> None:
        S = co.Cia402State
        n = node.node_id
        if co.statusword_has_fault(self._read_status(node)):
            log.warning("drive node %d in fault at start: resetting", n)
            self.sdo_write(n, co.OD_CONTROLWORD, 0, 0, 2)
            self.sdo_write(n, co.OD_CONTROLWORD, 0, int(co.Controlword.FAULT_RESET), 2)
            self._poll_state(node, (S.SWITCH_ON_DISABLED,), deadline, "fault reset")
        for cw, want in (
            (co.Controlword.SHUTDOWN, S.READY_TO_SWITCH_ON),
            (co.Controlword.SWITCH_ON, S.SWITCHED_ON),
            (co.Controlword.ENABLE_OPERATION, S.OPERATION_ENABLED),
        ):
            self.sdo_write(n, co.OD_CONTROLWORD, 0, int(cw), 2)
            node.last_cw = int(cw)
            self._poll_state(node, (want,), deadline, f"controlword 0x{int(cw):02X}")

    def _poll_state(
        self, node: _Node, want: tuple[co.Cia402State, ...], deadline: float, step: str
    ) -> None:
        while True:
            sw = self._read_status(node)
            if co.cia402_state(sw) in want:
                return
            if self.clock() >= deadline:
                raise DriveStartError(
                    f"drive node {node.node_id}: after {step} the statusword 0x6041 is 0x{sw:04X} "
                    f"({co.cia402_state(sw).name}), wanted {'/'.join(s.name for s in want)}"
                )
            self._pause(0.005)

    def _pause(self, dt: float) -> None:
        end = self.clock() + dt
        self._wait(end, lambda: False)

    def _wait_mode(self, node: _Node, deadline: float) -> None:
        while True:
            mode = self.sdo_read(node.node_id, co.OD_MODES_DISPLAY, 0, signed=True)
            if mode == co.MODE_PROFILE_VELOCITY:
                return
            if self.clock() >= deadline:
                raise DriveStartError(
                    f"drive node {node.node_id}: 0x6061 modes of operation display is {mode}, "
                    f"wanted {co.MODE_PROFILE_VELOCITY} (profile velocity)"
                )
            self._pause(0.005)

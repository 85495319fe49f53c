"""CANopen CiA 402 wheel drives on a python-can bus: start-up, cyclic commands, feedback, health.

``DriveSet(bus, cfg)`` (or ``DriveSet.from_config(cfg, bus)``) takes the ``drives``
configuration section (:class:`drivers.drive_config.DrivesConfig`). The loop calls
``command(left_mps, right_mps)`` and ``poll(now)`` every tick; ``poll`` drains the bus without
blocking, tracks heartbeats, EMCY and statuswords, sends the controller's own heartbeat, and
returns the wheels' feedback. Only ``start()`` and ``sdo_read``/``sdo_write`` block, each
bounded by a timeout.

A thin composition of the parts in :mod:`drivers.cia402` (the bus link and its SDO
transfers, the PDO maps and the set-up writes, the CiA 402 state machine, the heartbeat
supervision, the node records, the health report and the start-up procedure) and
:mod:`drivers.wheels` (sides, signs, units). Waiting is injectable (``sleep``, see
:mod:`drivers.cia402.link`): lockstep tests pass a function that advances the simulated
drives and the simulated clock.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable

import can

from drivers import canopen_codec as co
from drivers.cia402 import pdo
from drivers.cia402.health import drives_health, node_health
from drivers.cia402.heartbeat import HeartbeatProducer, HeartbeatWatch
from drivers.cia402.link import BusLink
from drivers.cia402.node import DriveNode
from drivers.cia402.startup import DriveError, DriveStartError, start_nodes
from drivers.cia402.state_machine import fault_reset_words
from drivers.drive_config import DrivesConfig
from drivers.drive_profiles import get_profile
from drivers.wheels import LEFT, WheelChannel
from mower_base.messages import DrivesHealth, WheelState

log = logging.getLogger(__name__)

__all__ = ["DriveError", "DriveSet", "DriveStartError"]


class DriveSet:
    """The wheel drives of one vehicle (any mix of ``zlac8015d`` and ``cia402`` nodes), and
    the blade's drive when the configuration has one."""

    def __init__(
        self,
        bus: can.BusABC,
        cfg: DrivesConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        self.bus = bus
        self.cfg = cfg
        self.units = cfg.units
        self.timeout_s = cfg.drive_heartbeat_timeout_ms / 1000.0
        self.clock = clock
        self.counters: Counter[str] = Counter()
        self.link = BusLink(
            bus,
            counters=self.counters,
            clock=clock,
            sleep=sleep,
            dispatch=self._handle,
            idle=self._tick_heartbeat,
            answered=self._answered,
            sdo_timeout_s=cfg.sdo_timeout_ms / 1000.0,
        )
        # Blocking expedited SDO (SdoAbortError / SdoTimeoutError name the node and object).
        self.sdo_read = self.link.read
        self.sdo_write = self.link.write
        self.nodes: dict[int, DriveNode] = {}
        table = cfg.wheel_channels
        for n in cfg.nodes:
            wheels = tuple(c for c in table if c.node_id == n.node_id)
            self._add_node(n.node_id, n.profile, wheels)
        if cfg.blade is not None:
            self._add_node(cfg.blade.node_id, cfg.blade.profile, (), blade=True)
        self.heartbeat = HeartbeatProducer(cfg.controller_heartbeat_ms / 1000.0)
        self.started = False
        self._want_enabled = False
        self._holding = False  # every node enabled and told nothing since: leaving is a fault
        self._holding_since_s: float | None = None  # the first poll's time once holding
        self._blade_rpm = 0.0
        self._started_at = 0.0

    def _add_node(
        self, node_id: int, profile: str, wheels: tuple[WheelChannel, ...], blade: bool = False
    ) -> None:
        self.nodes[node_id] = DriveNode(
            node_id, get_profile(profile), wheels, HeartbeatWatch(self.timeout_s), blade=blade
        )

    @classmethod
    def from_config(
        cls,
        cfg: DrivesConfig,
        bus: can.BusABC,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ) -> DriveSet:
        """Build from the ``drives`` configuration section."""
        return cls(bus, cfg, clock=clock, sleep=sleep)

    # ------------------------------------------------------------ transmit

    def _send_controlword(self, node: DriveNode, cw: int) -> None:
        data = co.pack_pdo(node.rpdo_maps[pdo.RPDO_CONTROL], (cw,))
        node.last_cw = cw
        self.link.send(co.CanFrame(co.rpdo_cob_id(pdo.RPDO_CONTROL, node.node_id), data))

    def _send_targets(self, node: DriveNode, left_mps: float, right_mps: float) -> None:
        cpr = self.units.counts_per_rev
        by_ch = {c.channel: c for c in node.channels}
        values = []
        for ch in node.profile.channels:
            c = by_ch.get(ch)
            if node.blade:
                values.append(node.profile.target_value(self._blade_rpm, cpr))
            elif c is None:
                values.append(0)
            else:
                rpm = self.units.mps_to_rpm(left_mps if c.side == LEFT else right_mps)
                values.append(node.profile.target_value(rpm * c.sign, cpr))
        data = co.pack_pdo(node.rpdo_maps[pdo.RPDO_TARGETS], values)
        self.link.send(co.CanFrame(co.rpdo_cob_id(pdo.RPDO_TARGETS, node.node_id), data))

    def _tick_heartbeat(self, now: float) -> None:
        if not self.heartbeat.due(now):
            return
        self.link.send(co.encode_heartbeat(self.cfg.controller_node_id, co.NmtState.OPERATIONAL))
        self.counters["heartbeats_tx"] += 1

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
            if kind in ("nmt", "sync") or node_id == self.cfg.controller_node_id:
                self.counters["other_frames"] += 1
            else:
                self.counters["unknown_node"] += 1
            return
        node.frames[kind] += 1
        try:
            if kind == "heartbeat":
                node.on_heartbeat(co.decode_heartbeat(data), now, self.started)
            elif kind == "emcy":
                node.on_emcy(co.decode_emcy(data), now)
            elif kind.startswith("tpdo"):
                node.on_tpdo(int(kind[4]), data, now)
            elif kind == "sdo_tx":
                node.alive = True
                self.counters["sdo_unexpected"] += 1
            else:
                self.counters["other_frames"] += 1
        except co.FrameError as exc:
            node.errors["malformed"] += 1
            self.counters["malformed"] += 1
            log.debug("node %d: malformed %s frame %s: %s", node.node_id, kind, data.hex(), exc)

    def _answered(self, node_id: int) -> None:
        node = self.nodes.get(node_id)
        if node is not None:
            node.frames["sdo_tx"] += 1
            node.alive = True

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
        self._blade_rpm = blade_rpm
        for node in self.nodes.values():
            self._send_targets(node, left_mps, right_mps)

    def poll(self, now: float) -> list[WheelState]:
        """Drain the bus without blocking; return feedback that arrived since the last poll."""
        self.link.drain(now)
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
                cw = node.enable.step(node.statusword, now)
                if cw is not None:
                    self._send_controlword(node, int(cw))
            out.extend(node.wheel_states(now, self.units))
        return out

    def tick(self, now: float) -> None:
        """Send the controller heartbeat if due (``poll`` does this too)."""
        self._tick_heartbeat(now)

    def keep_alive(self) -> None:
        """The controller heartbeat if due by the drive set's own clock (the loop calls this
        between its tasks): alive means the loop makes progress, not that a thread runs."""
        self._tick_heartbeat(self.clock())

    def _check_heartbeat(self, node: DriveNode, now: float) -> None:
        hb = node.heartbeat
        if not self.started or not hb.expired(now, since_s=self._started_at):
            return
        node.errors["heartbeat_lost"] += 1
        silent_s = now - (hb.last_s if hb.last_s is not None else self._started_at)
        log.error(
            "drive node %d: no heartbeat for %.0f ms (timeout %.0f ms)",
            node.node_id,
            silent_s * 1000.0,
            self.timeout_s * 1000.0,
        )

    def enable(self) -> None:
        """Re-enable the drives without blocking (after a quick stop or a fault reset)."""
        for node in self.nodes.values():
            node.enable.restart()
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
            for cw in fault_reset_words(node.last_cw):
                self._send_controlword(node, cw)
        self.counters["fault_resets"] += 1

    def stop(self) -> None:
        """Zero targets, disable (shutdown), NMT stop; then our heartbeat ends: the bus is quiet."""
        self._want_enabled = self._holding = False
        for node in self.nodes.values():
            self._send_targets(node, 0.0, 0.0)
            self._send_controlword(node, int(co.Controlword.SHUTDOWN))
            self.link.send(co.encode_nmt(co.NmtCommand.STOP, node.node_id))
        self.started = False
        self.heartbeat.stop()

    def health(self, now: float | None = None) -> DrivesHealth:
        now = self.clock() if now is None else now
        nodes = [
            node_health(
                n,
                now,
                started=self.started,
                timeout_s=self.timeout_s,
                holding=self._holding,
                holding_since_s=self._holding_since_s,
            )
            for n in self.nodes.values()
        ]
        return drives_health(nodes, now, timeout_s=self.timeout_s, counters=self.counters)

    # ------------------------------------------------------------ start-up

    def start(self, timeout_s: float = 5.0) -> None:
        """Bring every node to OPERATIONAL + operation enabled in profile velocity mode.

        Raises DriveStartError (naming the nodes) if one never boots or a step times out,
        SdoAbortError / SdoTimeoutError if its configuration is refused.
        """
        deadline = self.clock() + timeout_s
        self.started = False
        self.heartbeat.start(self.clock())
        for n in self.nodes.values():
            n.rebooted = False
            n.heartbeat.lost = False
            n.last_feedback_s = None
        try:
            start_nodes(self.link, self.nodes, self.cfg, deadline, timeout_s)
        except (DriveError, co.SdoError):
            self.heartbeat.stop()  # a failed start leaves the bus quiet
            raise
        self._started_at = self.clock()
        self.started = True
        self._want_enabled = False
        self._holding, self._holding_since_s = True, None
        log.info("drives %s started", sorted(self.nodes))

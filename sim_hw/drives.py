"""Emulated CANopen CiA 402 motor drives on a python-can bus (the other end of drivers.motors).

The emulated nodes of a :class:`SimDrives` share one python-can bus object (one socket on a
SocketCAN channel): every received frame reaches every node, and a frame one node sends
reaches its siblings too, as on a real bus. Each :class:`DriveEmulator` speaks byte-exact
CANopen through :mod:`drivers.canopen_codec`: an object dictionary behind an expedited SDO
server (abort codes for unknown objects, read-only writes, bad lengths, PDO mapping errors),
NMT, the boot-up message, the heartbeat producer, the consumer heartbeat with its
communication-loss behaviour (0x6007: a controller that dies makes the drive quick-stop), the
CiA 402 state machine, PDOs by the maps the controller writes, motor dynamics with
acceleration limits and a little noise, and encoder counts. What it shares with the drive set
it takes from the drivers' pure parts: the CiA 402 transitions
(:mod:`drivers.cia402.state_machine`), the PDO parameter objects (:mod:`drivers.cia402.pdo`),
the heartbeat schedule and supervision (:mod:`drivers.cia402.heartbeat`), the motor units of
each profile (:mod:`drivers.drive_profiles`) and the wheel table and ground units
(:mod:`drivers.wheels`, through the ``drives`` section).

Lockstep: nothing runs by itself. ``step(dt)`` advances the emulator's own clock, drains the
bus without blocking, updates the motors and sends what is due. Faults are injected by
methods: :meth:`DriveEmulator.inject_overcurrent` (with how long its cause lasts),
:meth:`DriveEmulator.disconnect` (stops answering until :meth:`DriveEmulator.reconnect`), and
``boot_delay_s`` (boots late; ``math.inf`` never boots).
"""

from __future__ import annotations

import copy
import logging
import math
import queue
import random
import threading
import time
from collections import defaultdict, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from drivers import canopen_codec as co
from drivers.canbus import open_bus, to_message
from drivers.cia402 import pdo
from drivers.cia402.heartbeat import HeartbeatProducer, HeartbeatWatch, consumer_fields
from drivers.cia402.state_machine import device_transition, fault_reset_edge
from drivers.drive_config import DrivesConfig
from drivers.drive_profiles import DriveProfile, get_profile
from drivers.wheels import WheelChannel, WheelUnits, side_means, wheel_table

log = logging.getLogger(__name__)


@dataclass
class _Obj:
    value: int
    size: int
    signed: bool = False
    access: str = "rw"  # rw | ro | wo
    mappable: bool = False


@dataclass
class _Pdo:
    """Live state of one PDO (from its communication and mapping parameters)."""

    number: int  # 1..4
    next_s: float = 0.0
    sync_count: int = 0


@dataclass
class _Motor:
    rpm: float = 0.0  # true motor speed
    counts_f: float = 0.0  # true position in counts (unwrapped)
    faulted: bool = False


@dataclass
class EmulatorEvent:
    t_s: float
    what: str
    detail: str = ""


@dataclass
class _Stats:
    rx: int = 0
    tx: int = 0
    sdo: int = 0
    aborts: int = 0
    rpdo: int = 0
    bad_rpdo: int = 0
    ignored: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)


class FrameBus(VirtualBus):
    """python-can's virtual bus for the emulators' end, without the deep copy of each frame.

    :class:`can.interfaces.virtual.VirtualBus` deep-copies every frame it sends, once per
    other bus on the channel. The emulators build a new :class:`can.Message` for every frame
    and never touch it again, and no receiver modifies a received frame, so this bus hands
    the frame itself to the one other bus of a lockstep run (the controller's), stamped as
    the virtual bus stamps its copies (time, channel, ``is_rx``), and a shallow copy to each
    further one. :meth:`drain` takes every waiting frame at once, without ``recv``'s
    filter and timeout machinery (this bus has no filters)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        receivers = [q for q in self.channel if q is not self.queue]
        stamp = time.time()
        for k, bus_queue in enumerate(receivers):
            out = msg if k == 0 else copy.copy(msg)
            out.timestamp, out.channel, out.is_rx = stamp, self.channel_id, True
            try:
                bus_queue.put(out, block=True, timeout=timeout)
            except queue.Full:
                raise can.CanOperationError(
                    "Could not send message to one or more recipients"
                ) from None

    def drain(self) -> list[can.Message]:
        """Every frame waiting for this bus, in order (never blocks)."""
        self._check_if_open()
        out = []
        get = self.queue.get_nowait
        try:
            while True:
                out.append(get())
        except queue.Empty:
            return out


def open_emulator_bus(cfg: Any, **extra: Any) -> can.BusABC:
    """The emulators' bus for a ``drives.can`` section: a :class:`FrameBus` on a virtual
    channel, else what :func:`drivers.canbus.open_bus` opens."""
    if cfg.interface == "virtual" and not extra:
        return FrameBus(channel=cfg.channel, receive_own_messages=False)
    return open_bus(cfg, **extra)


class SharedBus:
    """One python-can bus for several emulated nodes: :meth:`port` gives each node a bus-like
    object. A frame is received once and handed to every port (python-can's virtual bus
    deep-copies each frame for every bus object on its channel: one object for all nodes
    instead of one per node removes most of that); a port's ``send`` goes on the bus and
    into its siblings' inboxes. Nodes never modify a received message, so ports share it."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._ports: list[BusPort] = []

    def port(self) -> BusPort:
        p = BusPort(self)
        self._ports.append(p)
        return p

    def pump(self) -> None:
        """Move every frame waiting on the bus into every port's inbox (never blocks)."""
        if isinstance(self.bus, FrameBus):
            frames = self.bus.drain()
            for p in self._ports:
                p.inbox.extend(frames)
            return
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            for p in self._ports:
                p.inbox.append(msg)

    def send_from(self, sender: BusPort, msg: can.Message) -> None:
        self.bus.send(msg)
        for p in self._ports:
            if p is not sender:
                p.inbox.append(msg)

    def release(self, port: BusPort) -> None:
        """A port is done; the bus shuts down with the last one."""
        if port in self._ports:
            self._ports.remove(port)
            if not self._ports:
                self.bus.shutdown()


class BusPort:
    """What one emulated node sees of a :class:`SharedBus`: send, recv (non-blocking), shutdown."""

    def __init__(self, shared: SharedBus) -> None:
        self.shared = shared
        self.inbox: deque[can.Message] = deque()

    def send(self, msg: can.Message) -> None:
        self.shared.send_from(self, msg)

    def recv(self, timeout: float = 0.0) -> can.Message | None:
        if not self.inbox:
            self.shared.pump()
        return self.inbox.popleft() if self.inbox else None

    def shutdown(self) -> None:
        self.shared.release(self)


class DriveEmulator:
    """One CANopen drive node (profile ``zlac8015d`` or ``cia402``) on a python-can bus."""

    def __init__(
        self,
        bus: can.BusABC | BusPort,
        node_id: int,
        profile: DriveProfile | str,
        *,
        counts_per_rev: int | None = None,
        boot_delay_s: float = 0.0,
        seed: int = 0,
        velocity_noise_rpm: float = 0.05,
        initial_counts: int = 0,
        mode_switch_delay_s: float = 0.02,
        state_delay_s: float = 0.0,
    ) -> None:
        self.bus = bus
        self.node_id = co.check_node_id(node_id)
        self.profile = get_profile(profile) if isinstance(profile, str) else profile
        self.cpr = self.profile.cpr(counts_per_rev)
        self.boot_delay_s = boot_delay_s
        self.velocity_noise_rpm = velocity_noise_rpm
        self.mode_switch_delay_s = mode_switch_delay_s
        self.state_delay_s = state_delay_s
        self._rng = random.Random(seed)
        self.now_s = 0.0
        self.booted = False
        self.connected = True
        self.nmt = co.NmtState.BOOTUP
        self.state = co.Cia402State.SWITCH_ON_DISABLED
        self.events: list[EmulatorEvent] = []
        self.stats = _Stats()
        self.motors: dict[int, _Motor] = {
            ch: _Motor(counts_f=float(initial_counts)) for ch in self.profile.channels
        }
        self.od: dict[tuple[int, int], _Obj] = {}
        self._maps: dict[int, co.PdoMap] = {}
        self._rpdo_cobs: dict[int, int] | None = None
        self._pdos_t = {n: _Pdo(n) for n in range(1, 5)}
        self._heartbeat = HeartbeatProducer(0.0)  # 0x1017; off until written
        self._consumer: HeartbeatWatch | None = None  # 0x1016:1; None while its time is 0
        self._mode_due: tuple[float, int] | None = None
        self._state_due: tuple[float, co.Cia402State] | None = None
        self._last_cw = 0
        self._fault_code = 0
        self._fault_cause_until_s = -math.inf  # an injected fault's cause persists until then

    # ------------------------------------------------------------ object dictionary

    def _init_od(self) -> None:
        n = self.node_id
        od: dict[tuple[int, int], _Obj] = {}

        def add(
            index: int,
            sub: int,
            value: int,
            size: int,
            signed: bool = False,
            access: str = "rw",
            mappable: bool = False,
        ) -> None:
            od[(index, sub)] = _Obj(value, size, signed, access, mappable)

        add(co.OD_DEVICE_TYPE, 0, self.profile.device_type, 4, access="ro")
        add(co.OD_ERROR_REGISTER, 0, 0, 1, access="ro", mappable=True)
        add(co.OD_CONSUMER_HEARTBEAT, 0, 1, 1, access="ro")
        add(co.OD_CONSUMER_HEARTBEAT, 1, 0, 4)
        add(co.OD_PRODUCER_HEARTBEAT, 0, 0, 2)
        add(0x1018, 0, 1, 1, access="ro")
        add(0x1018, 1, 0x0000_05A5, 4, access="ro")  # vendor id (emulator)
        for number in pdo.PDO_NUMBERS:
            off = 0 if number == 1 else co.PDO_COB_INVALID  # only PDO 1 on by default
            rx, tx = pdo.comm_index(True, number), pdo.comm_index(False, number)
            add(rx, 0, 2, 1, access="ro")
            add(rx, 1, co.rpdo_cob_id(number, n) | off, 4)
            add(rx, 2, pdo.TRANSMISSION_EVENT, 1)
            add(tx, 0, 5, 1, access="ro")
            add(tx, 1, co.tpdo_cob_id(number, n) | off, 4)
            add(tx, 2, pdo.TRANSMISSION_EVENT, 1)
            add(tx, 3, 0, 2)
            add(tx, 5, 0, 2)
            for mapping in (pdo.map_index(True, number), pdo.map_index(False, number)):
                add(mapping, 0, 0, 1)
                for s in range(1, 9):
                    add(mapping, s, 0, 4)
        # Vendor defaults that differ from what the controller wants (it must rewrite them).
        first = self.profile.subindex(self.profile.channels[0])
        od[(co.OD_RPDO_MAP, 0)].value = 1
        od[(co.OD_RPDO_MAP, 1)].value = co.PdoEntry(co.OD_CONTROLWORD, 0, 16).mapping_value
        od[(co.OD_TPDO_MAP, 0)].value = 2
        od[(co.OD_TPDO_MAP, 1)].value = co.PdoEntry(co.OD_STATUSWORD, 0, 16).mapping_value
        od[(co.OD_TPDO_MAP, 2)].value = co.PdoEntry(co.OD_POSITION_ACTUAL, first, 32).mapping_value
        add(co.OD_ABORT_CONNECTION, 0, 1, 2, signed=True)
        add(0x603F, 0, 0, 2, access="ro", mappable=True)
        add(co.OD_CONTROLWORD, 0, 0, 2, mappable=True)
        add(co.OD_STATUSWORD, 0, co.STATUS_BITS[self.state], 2, access="ro", mappable=True)
        add(co.OD_QUICK_STOP_OPTION, 0, 2, 2, signed=True)
        add(co.OD_MODES, 0, 0, 1, signed=True, mappable=True)
        add(co.OD_MODES_DISPLAY, 0, 0, 1, signed=True, access="ro", mappable=True)
        add(0x6502, 0, 0x0000_0005, 4, access="ro")  # pp + pv supported
        subs = [self.profile.subindex(c) for c in self.profile.channels]
        for index, signed, access, mappable in (
            (co.OD_POSITION_ACTUAL, True, "ro", True),
            (co.OD_VELOCITY_ACTUAL, True, "ro", True),
            (co.OD_TARGET_VELOCITY, True, "rw", True),
            (co.OD_PROFILE_ACCEL, False, "rw", False),
            (co.OD_PROFILE_DECEL, False, "rw", False),
            (co.OD_QUICK_STOP_DECEL, False, "rw", False),
        ):
            if self.profile.per_channel_subindex:
                add(index, 0, len(subs), 1, access="ro")
            for s in subs:
                add(index, s, 0, 4, signed=signed, access=access, mappable=mappable)
        for s in subs:
            od[(co.OD_PROFILE_ACCEL, s)].value = self.profile.accel_value(1000.0, self.cpr)
            od[(co.OD_PROFILE_DECEL, s)].value = self.profile.accel_value(1000.0, self.cpr)
            od[(co.OD_QUICK_STOP_DECEL, s)].value = self.profile.accel_value(10000.0, self.cpr)
        self.od = od
        self._maps: dict[int, co.PdoMap] = {}  # PDO maps as read from the OD, by map index
        self._rpdo_cobs: dict[int, int] | None = None  # valid RPDO COB-ID -> its number
        self._update_feedback_objects(noise=False)

    def read(self, index: int, subindex: int = 0) -> int:
        """Read an object directly (tests; no bus traffic)."""
        return self.od[(index, subindex)].value

    # ------------------------------------------------------------ fault injection

    def inject_overcurrent(self, channel: int | None = None, *, lasts_s: float = 0.0) -> None:
        """Over-current on ``channel``: fault reaction, FAULT state, EMCY 0x2310. The cause
        lasts ``lasts_s`` (0: a trip that is over at once); until then a fault reset is
        refused and the drive stays in FAULT (CiA 402 leaves FAULT only once the fault is
        gone); after it the drive still waits in FAULT for a reset."""
        ch = self.profile.channels[0] if channel is None else channel
        self.motors[ch].faulted = True
        self._fault_code = 0x2310
        self._fault_cause_until_s = self.now_s + lasts_s
        self._enter_fault(
            0x2310, 0x03, f"over-current on channel {ch}", vendor=bytes((ch, 0, 0, 0, 0))
        )

    def disconnect(self) -> None:
        """The drive stops answering: it neither receives nor sends from now on (cut wire)."""
        self.connected = False
        self._event("disconnected")

    def reconnect(self) -> None:
        self.connected = True
        self._event("reconnected")

    # ------------------------------------------------------------ lockstep

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` seconds: boot, drain the bus, monitor, move motors, transmit."""
        self.now_s += dt_s
        if not self.booted:
            if self.now_s >= self.boot_delay_s:
                self._boot()
            else:
                self._drain(discard=True)
                return
        self._drain(discard=not self.connected)
        self._monitor_consumer()
        self._apply_due()
        self._dynamics(dt_s)
        self._produce()

    def _event(self, what: str, detail: str = "") -> None:
        self.events.append(EmulatorEvent(self.now_s, what, detail))
        log.debug("node %d at %.3f s: %s %s", self.node_id, self.now_s, what, detail)

    def first_event(self, what: str) -> EmulatorEvent | None:
        return next((e for e in self.events if e.what == what), None)

    def _boot(self) -> None:
        self.booted = True
        self._init_od()
        self.state = co.Cia402State.SWITCH_ON_DISABLED
        self._set_status()
        self.nmt = co.NmtState.PRE_OPERATIONAL
        self._consumer = None
        self._heartbeat.stop()
        self._event("boot")
        self._send(co.encode_heartbeat(self.node_id, co.NmtState.BOOTUP))

    def _send(self, frame: co.CanFrame) -> None:
        if not self.connected:
            return
        self.bus.send(to_message(frame))
        self.stats.tx += 1

    def _drain(self, discard: bool) -> None:
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return
            if discard:
                continue
            self.stats.rx += 1
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                self.stats.ignored += 1
                continue
            self._handle(msg.arbitration_id, bytes(msg.data))

    def _handle(self, can_id: int, data: bytes) -> None:
        kind, node = co.classify(can_id)
        self.stats.by_kind[kind] = self.stats.by_kind.get(kind, 0) + 1
        if kind == "nmt":
            self._handle_nmt(data)
            return
        if self.nmt == co.NmtState.STOPPED:
            if kind == "heartbeat":
                self._handle_heartbeat(node, data)
            return
        if kind == "sdo_rx" and node == self.node_id:
            self._handle_sdo(data)
        elif kind == "heartbeat":
            self._handle_heartbeat(node, data)
        elif kind == "sync":
            self._handle_sync()
        elif self.nmt == co.NmtState.OPERATIONAL:
            self._handle_rpdo(can_id, data)

    # ------------------------------------------------------------ NMT and heartbeat

    def _handle_nmt(self, data: bytes) -> None:
        try:
            command, target = co.decode_nmt(data)
        except co.FrameError:
            self.stats.ignored += 1
            return
        if target not in (0, self.node_id):
            return
        if command == co.NmtCommand.START:
            if self.nmt != co.NmtState.OPERATIONAL:
                self.nmt = co.NmtState.OPERATIONAL
                for p in self._pdos_t.values():
                    p.next_s = self.now_s
                    p.sync_count = 0
                self._event("nmt", "operational")
        elif command == co.NmtCommand.STOP:
            self.nmt = co.NmtState.STOPPED
            self._event("nmt", "stopped")
        elif command == co.NmtCommand.PRE_OPERATIONAL:
            self.nmt = co.NmtState.PRE_OPERATIONAL
            self._event("nmt", "pre-operational")
        else:  # reset node / reset communication: boot again
            self._event("nmt", command.name.lower())
            self._boot()

    def _handle_heartbeat(self, producer: int, data: bytes) -> None:
        watched, _ = consumer_fields(self.od[(co.OD_CONSUMER_HEARTBEAT, 1)].value)
        if self._consumer is None or watched != producer or len(data) != 1:
            return
        if self._consumer.heard(self.now_s):
            self._event("consumer_heartbeat_resumed")

    def _monitor_consumer(self) -> None:
        if self._consumer is not None and self._consumer.expired(self.now_s):
            _, time_ms = consumer_fields(self.od[(co.OD_CONSUMER_HEARTBEAT, 1)].value)
            self._event("consumer_heartbeat_lost", f"after {time_ms} ms")
            if self.nmt != co.NmtState.STOPPED:  # no EMCY in STOPPED (CiA 301)
                self._send(co.encode_emcy(self.node_id, co.Emcy(0x8130, 0x11)))
            action = self.od[(co.OD_ABORT_CONNECTION, 0)].value
            if action == 1:
                self._enter_fault(0x8130, 0x11, "heartbeat loss", emcy=False)
            elif action == 2:
                self._set_state(co.Cia402State.SWITCH_ON_DISABLED)
            elif action == 3 and self.state == co.Cia402State.OPERATION_ENABLED:
                self._set_state(co.Cia402State.QUICK_STOP_ACTIVE)

    def _handle_sync(self) -> None:
        if self.nmt != co.NmtState.OPERATIONAL:
            return
        for p in self._pdos_t.values():
            comm = pdo.comm_index(False, p.number)
            cob = self.od[(comm, 1)].value
            ttype = self.od[(comm, 2)].value
            if cob & co.PDO_COB_INVALID or not 1 <= ttype <= 240:
                continue
            p.sync_count += 1
            if p.sync_count >= ttype:
                p.sync_count = 0
                self._send_tpdo(p.number)

    # ------------------------------------------------------------ SDO server

    def _handle_sdo(self, data: bytes) -> None:
        self.stats.sdo += 1
        try:
            req = co.decode_sdo_request(data)
        except co.FrameError:
            index, sub = (
                (int.from_bytes(data[1:3], "little"), data[3]) if len(data) >= 4 else (0, 0)
            )
            self._abort(index, sub, co.ABORT_BAD_COMMAND)
            return
        if req.kind == co.SdoKind.ABORT:
            return
        obj = self.od.get((req.index, req.subindex))
        if obj is None:
            known = any(i == req.index for i, _ in self.od)
            self._abort(
                req.index, req.subindex, co.ABORT_NO_SUBINDEX if known else co.ABORT_NO_OBJECT
            )
            return
        if req.kind == co.SdoKind.UPLOAD:
            if obj.access == "wo":
                self._abort(req.index, req.subindex, co.ABORT_WRITE_ONLY)
                return
            payload = co.encode_value(obj.value, obj.size, obj.signed)
            self._send(
                co.encode_sdo_upload_response(self.node_id, req.index, req.subindex, payload)
            )
            return
        if obj.access == "ro":
            self._abort(req.index, req.subindex, co.ABORT_READ_ONLY)
            return
        if len(req.data) != obj.size:
            code = 0x06070012 if len(req.data) > obj.size else 0x06070013
            self._abort(req.index, req.subindex, code)
            return
        value = co.decode_value(req.data, obj.signed)
        code = self._write(req.index, req.subindex, value)
        if code:
            self._abort(req.index, req.subindex, code)
        else:
            self._send(co.encode_sdo_download_response(self.node_id, req.index, req.subindex))

    def _abort(self, index: int, sub: int, code: int) -> None:
        self.stats.aborts += 1
        self._send(co.encode_sdo_abort(self.node_id, index, sub, code))

    def _write(self, index: int, sub: int, value: int) -> int:
        """Apply a write with its side effects; return an abort code or 0."""
        obj = self.od[(index, sub)]
        param = pdo.parameter_of(index)
        if param is not None and param[0] == "comm":
            if sub == 1:
                valid_now = not obj.value & co.PDO_COB_INVALID
                if (
                    valid_now
                    and not value & co.PDO_COB_INVALID
                    and (value & 0x7FF) != (obj.value & 0x7FF)
                ):
                    return co.ABORT_INVALID_VALUE  # change the COB-ID only while disabled
            if sub == 2 and not pdo.valid_transmission_type(value):
                return co.ABORT_INVALID_VALUE
        elif param is not None:  # a mapping parameter
            comm = pdo.comm_index(param[1], param[2])
            if not self.od[(comm, 1)].value & co.PDO_COB_INVALID:
                return co.ABORT_DEVICE_STATE  # map only while the PDO is disabled
            if sub == 0:
                if value > 8:
                    return co.ABORT_PDO_LENGTH
                bits = 0
                for s in range(1, value + 1):
                    entry = co.PdoEntry.from_mapping_value(self.od[(index, s)].value)
                    target = self.od.get((entry.index, entry.subindex))
                    if target is None or not target.mappable or target.size * 8 != entry.bits:
                        return co.ABORT_NOT_MAPPABLE
                    bits += entry.bits
                if bits > 64:
                    return co.ABORT_PDO_LENGTH
            else:
                if self.od[(index, 0)].value != 0:
                    return co.ABORT_DEVICE_STATE  # sub 0 must be 0 while entries change
                entry = co.PdoEntry.from_mapping_value(value)
                target = self.od.get((entry.index, entry.subindex))
                if value and (target is None or not target.mappable):
                    return co.ABORT_NOT_MAPPABLE
                if value and target is not None and target.size * 8 != entry.bits:
                    return co.ABORT_NOT_MAPPABLE
        elif index == co.OD_MODES:
            if value not in (1, 3, 4):
                return co.ABORT_INVALID_VALUE
            self._mode_due = (self.now_s + self.mode_switch_delay_s, value)
        elif index == co.OD_CONSUMER_HEARTBEAT:
            time_ms = consumer_fields(value)[1]
            self._consumer = HeartbeatWatch(time_ms / 1000.0) if time_ms else None
        elif index == co.OD_PRODUCER_HEARTBEAT:
            self._heartbeat = HeartbeatProducer(value / 1000.0)
            if value:
                self._heartbeat.start(self.now_s + self._heartbeat.period_s)
        elif (
            index in (co.OD_PROFILE_ACCEL, co.OD_PROFILE_DECEL, co.OD_QUICK_STOP_DECEL)
            and value <= 0
        ):
            return co.ABORT_INVALID_VALUE
        obj.value = value
        self._maps.pop(index, None)  # a map entry changed: read that map again
        if param is not None and param[:2] == ("comm", True):
            self._rpdo_cobs = None
        if index == co.OD_CONTROLWORD:
            self._controlword(value)
        return 0

    # ------------------------------------------------------------ PDOs

    def _pdo_map(self, map_index: int) -> co.PdoMap:
        """The map at ``map_index`` (0x1600.., 0x1A00..), read from the OD once per change."""
        pdo_map = self._maps.get(map_index)
        if pdo_map is None:
            pdo_map = self._maps[map_index] = self._read_pdo_map(map_index)
        return pdo_map

    def _read_pdo_map(self, map_index: int) -> co.PdoMap:
        count = self.od[(map_index, 0)].value
        out = []
        for s in range(1, count + 1):
            entry = co.PdoEntry.from_mapping_value(self.od[(map_index, s)].value)
            target = self.od[(entry.index, entry.subindex)]
            out.append(co.PdoEntry(entry.index, entry.subindex, entry.bits, target.signed))
        return tuple(out)

    def _rpdo_number(self, can_id: int) -> int | None:
        """The RPDO (1..4) this node receives on ``can_id``, or None: every node sees every
        frame on the bus, most of them the others' PDOs (the table follows the OD)."""
        if self._rpdo_cobs is None:
            self._rpdo_cobs = {}
            for number in pdo.PDO_NUMBERS:
                cob = self.od[(pdo.comm_index(True, number), 1)].value
                if not cob & co.PDO_COB_INVALID:
                    self._rpdo_cobs.setdefault(cob & 0x7FF, number)
        return self._rpdo_cobs.get(can_id)

    def _handle_rpdo(self, can_id: int, data: bytes) -> None:
        number = self._rpdo_number(can_id)
        if number is None:
            return
        pdo_map = self._pdo_map(pdo.map_index(True, number))
        try:
            values = co.unpack_pdo(pdo_map, data)
        except co.FrameError:
            self.stats.bad_rpdo += 1
            self._send(co.encode_emcy(self.node_id, co.Emcy(0x8210, 0x11)))  # PDO length
            return
        self.stats.rpdo += 1
        for entry, value in zip(pdo_map, values, strict=True):
            self.od[(entry.index, entry.subindex)].value = value
            if entry.index == co.OD_CONTROLWORD:
                self._controlword(value)

    def _send_tpdo(self, number: int) -> None:
        cob = self.od[(pdo.comm_index(False, number), 1)].value
        pdo_map = self._pdo_map(pdo.map_index(False, number))
        if not pdo_map:
            return
        values = [self.od[(e.index, e.subindex)].value for e in pdo_map]
        self._send(co.CanFrame(cob & 0x7FF, co.pack_pdo(pdo_map, values)))

    def _produce(self) -> None:
        if self._heartbeat.due(self.now_s):
            self._send(co.encode_heartbeat(self.node_id, self.nmt))
        if self.nmt != co.NmtState.OPERATIONAL:
            return
        for p in self._pdos_t.values():
            comm = pdo.comm_index(False, p.number)
            cob = self.od[(comm, 1)].value
            ttype = self.od[(comm, 2)].value
            timer_ms = self.od[(comm, 5)].value
            if cob & co.PDO_COB_INVALID or ttype < 254 or timer_ms == 0:
                continue
            if self.now_s + 1e-9 >= p.next_s:
                self._send_tpdo(p.number)
                p.next_s = max(p.next_s + timer_ms / 1000.0, self.now_s)

    # ------------------------------------------------------------ CiA 402

    def _set_status(self) -> None:
        sw = co.STATUS_BITS[self.state] | 0x0200  # bit 9 remote
        if self.od:
            self.od[(co.OD_STATUSWORD, 0)].value = sw

    def _set_state(self, state: co.Cia402State) -> None:
        if state == self.state:
            return
        self._event("state", state.name)
        if state == co.Cia402State.QUICK_STOP_ACTIVE:
            self._event("quick_stop")
        self.state = state
        self._set_status()

    def _request_state(self, state: co.Cia402State) -> None:
        if self.state_delay_s > 0:
            self._state_due = (self.now_s + self.state_delay_s, state)
        else:
            self._set_state(state)

    def _enter_fault(
        self, code: int, register: int, why: str, *, emcy: bool = True, vendor: bytes = bytes(5)
    ) -> None:
        self._event("fault", f"0x{code:04X} {why}")
        self.od[(0x603F, 0)].value = code
        self.od[(co.OD_ERROR_REGISTER, 0)].value = register
        self._set_state(co.Cia402State.FAULT)
        if emcy:
            self._send(co.encode_emcy(self.node_id, co.Emcy(code, register, vendor)))

    def _controlword(self, cw: int) -> None:
        rising_reset = fault_reset_edge(cw, self._last_cw)
        self._last_cw = cw
        S = co.Cia402State
        if self.state == S.FAULT:
            if rising_reset and self.now_s < self._fault_cause_until_s:
                self._event("fault_reset_refused", "the cause persists")
            elif rising_reset:
                for m in self.motors.values():
                    m.faulted = False
                self.od[(0x603F, 0)].value = 0
                self.od[(co.OD_ERROR_REGISTER, 0)].value = 0
                self._set_state(S.SWITCH_ON_DISABLED)
                self._event("fault_reset")
                self._send(co.encode_emcy(self.node_id, co.Emcy(0, 0)))
            return
        target = device_transition(self.state, cw)
        if target == S.QUICK_STOP_ACTIVE:
            self._set_state(target)  # a quick stop acts at once
        elif target is not None:
            self._request_state(target)

    def _apply_due(self) -> None:
        if self._mode_due is not None and self.now_s >= self._mode_due[0]:
            self.od[(co.OD_MODES_DISPLAY, 0)].value = self._mode_due[1]
            self._mode_due = None
        if self._state_due is not None and self.now_s >= self._state_due[0]:
            self._set_state(self._state_due[1])
            self._state_due = None

    # ------------------------------------------------------------ motors

    def motor_rpm(self, channel: int) -> float:
        """True motor speed of a channel (rpm, motor side, drive's sign convention)."""
        return self.motors[channel].rpm

    def _dynamics(self, dt_s: float) -> None:
        S = co.Cia402State
        mode = self.od[(co.OD_MODES_DISPLAY, 0)].value
        running = self.state == S.OPERATION_ENABLED and mode == co.MODE_PROFILE_VELOCITY
        for ch, m in self.motors.items():
            sub = self.profile.subindex(ch)
            if running and not m.faulted:
                value = self.od[(co.OD_TARGET_VELOCITY, sub)].value
                target = self.profile.target_rpm(value, self.cpr)
            else:
                target = 0.0
            if self.state in (S.QUICK_STOP_ACTIVE, S.FAULT, S.FAULT_REACTION_ACTIVE):
                rate = self.profile.accel_rpm_per_s(
                    self.od[(co.OD_QUICK_STOP_DECEL, sub)].value, self.cpr
                )
            elif abs(target) > abs(m.rpm) and target * m.rpm >= 0:
                rate = self.profile.accel_rpm_per_s(
                    self.od[(co.OD_PROFILE_ACCEL, sub)].value, self.cpr
                )
            else:
                rate = self.profile.accel_rpm_per_s(
                    self.od[(co.OD_PROFILE_DECEL, sub)].value, self.cpr
                )
            dv = target - m.rpm
            limit = rate * dt_s
            m.rpm += max(-limit, min(limit, dv))
            m.counts_f += m.rpm / 60.0 * self.cpr * dt_s
        if self.state == S.QUICK_STOP_ACTIVE and all(
            abs(m.rpm) < 1e-6 for m in self.motors.values()
        ):
            if self.od[(co.OD_QUICK_STOP_OPTION, 0)].value in (1, 2, 3, 4):
                self._set_state(S.SWITCH_ON_DISABLED)
                self._event("stopped")
        self._update_feedback_objects(noise=True)

    def _update_feedback_objects(self, noise: bool) -> None:
        for ch, m in self.motors.items():
            sub = self.profile.subindex(ch)
            rpm = m.rpm
            if noise and self.velocity_noise_rpm > 0 and abs(rpm) > 1e-9:
                rpm += self._rng.gauss(0.0, self.velocity_noise_rpm)
            self.od[(co.OD_VELOCITY_ACTUAL, sub)].value = self.profile.actual_value(rpm, self.cpr)
            self.od[(co.OD_POSITION_ACTUAL, sub)].value = co.wrap_int32(math.floor(m.counts_f))

    def shutdown(self) -> None:
        self.bus.shutdown()


class SimDrives:
    """The emulated drives of a ``drives`` configuration section, on one shared bus object.

    ``wheel_speeds_mps()`` gives each wheel's true ground speed (forward positive), which a
    vehicle model integrates; ``step(dt)`` advances every emulator in lockstep. The wheel
    table (which channel turns which wheel, on which side, which way) and the ground units are
    the section's (:mod:`drivers.wheels`).
    """

    def __init__(
        self,
        cfg: DrivesConfig,
        *,
        seed: int = 0,
        boot_delay_s: Mapping[int, float] | None = None,
        initial_counts: Mapping[int, int] | None = None,
        bus_kwargs: Mapping[str, Any] | None = None,
        **emulator_kwargs: Any,
    ) -> None:
        self.cfg = cfg
        self.units = WheelUnits.of(cfg.wheel)
        self.wheels = wheel_table(cfg.nodes)
        self.emulators: dict[int, DriveEmulator] = {}
        self.bus = SharedBus(open_emulator_bus(cfg.can, **dict(bus_kwargs or {})))
        for k, node in enumerate(cfg.nodes):
            self.emulators[node.node_id] = DriveEmulator(
                self.bus.port(),
                node.node_id,
                node.profile,
                counts_per_rev=self.units.counts_per_rev,
                boot_delay_s=(boot_delay_s or {}).get(node.node_id, 0.0),
                seed=seed + k,
                initial_counts=(initial_counts or {}).get(node.node_id, 0),
                **emulator_kwargs,
            )
        self.blade: DriveEmulator | None = None
        if cfg.blade is not None:  # the blade motor: one more drive on the bus, moving no wheel
            self.blade = DriveEmulator(
                self.bus.port(),
                cfg.blade.node_id,
                cfg.blade.profile,
                counts_per_rev=self.units.counts_per_rev,
                seed=seed + len(self.emulators),
                **emulator_kwargs,
            )
            self.emulators[cfg.blade.node_id] = self.blade

    def blade_rpm(self) -> float:
        """True blade motor speed (0 without a blade drive)."""
        return self.blade.motor_rpm(1) if self.blade is not None else 0.0

    def emulator(self, node_id: int) -> DriveEmulator:
        return self.emulators[node_id]

    def step(self, dt_s: float) -> None:
        for e in self.emulators.values():
            e.step(dt_s)

    def wheel_speeds_mps(self) -> dict[str, float]:
        return {c.wheel: self._ground_mps(c) for c in self.wheels}

    def side_speeds_mps(self) -> tuple[float, float]:
        """Mean true ground speed of the left and of the right wheels."""
        by_side: dict[str, list[float]] = defaultdict(list)
        for c in self.wheels:
            by_side[c.side].append(self._ground_mps(c))
        return side_means(by_side)

    def _ground_mps(self, c: WheelChannel) -> float:
        return c.sign * self.units.rpm_to_mps(self.emulators[c.node_id].motor_rpm(c.channel))

    def nodes(self) -> Iterable[DriveEmulator]:
        return self.emulators.values()

    def run_realtime(self, period_s: float = 0.001) -> threading.Event:
        """Step in real time from a daemon thread (``mower-ctl --sim``); set the event to stop.

        Lockstep tests do not use this; they call :meth:`step` themselves.
        """
        stop = threading.Event()

        def run() -> None:
            last = time.monotonic()
            while not stop.is_set():
                now = time.monotonic()
                self.step(now - last)
                last = now
                stop.wait(period_s)

        threading.Thread(target=run, name="sim-drives", daemon=True).start()
        return stop

    def shutdown(self) -> None:
        for e in self.emulators.values():
            e.shutdown()

"""Cross-check against the independent PyPI ``canopen`` package on a virtual bus.

A shared codec can hide a bug that is the same on both sides, so each side is also run
against canopen: its SDO client, NMT master, PDO mapping procedure and PDO decoder against
our drive emulator; its LocalNode (SDO server, heartbeat and EMCY producer) against our
DriveSet's SDO client and decoders. These run in real time (canopen uses a Notifier thread).
"""

from __future__ import annotations

import struct
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import replace

import canopen
import pytest
from canopen.objectdictionary import ODRecord, ODVariable, datatypes

from drivers import canopen_codec as co
from drivers.canbus import open_bus
from drivers.drive_config import CanBusConfig, ChannelConfig, DrivesConfig, NodeConfig
from drivers.motors import DriveSet
from sim_hw.drives import DriveEmulator


def _var(name: str, index: int, sub: int, dtype: int, access: str = "rw", default: int = 0):
    v = ODVariable(name, index, sub)
    v.data_type = dtype
    v.access_type = access
    v.default = default
    return v


def _record(name: str, index: int, members: list[tuple[int, str, int]]) -> ODRecord:
    r = ODRecord(name, index)
    for sub, member, dtype in members:
        r.add_member(_var(member, index, sub, dtype))
    return r


def zlac_od() -> canopen.ObjectDictionary:
    """The part of a ZLAC8015D's dictionary this test touches, built in code (no EDS)."""
    od = canopen.ObjectDictionary()
    od.add_object(_var("Device type", 0x1000, 0, datatypes.UNSIGNED32, "ro"))
    od.add_object(_var("Producer heartbeat time", 0x1017, 0, datatypes.UNSIGNED16))
    u8, u16, u32, i32 = (
        datatypes.UNSIGNED8,
        datatypes.UNSIGNED16,
        datatypes.UNSIGNED32,
        datatypes.INTEGER32,
    )
    for i in range(4):
        od.add_object(
            _record(
                f"TPDO{i + 1} communication",
                0x1800 + i,
                [
                    (0, "highest", u8),
                    (1, "COB-ID", u32),
                    (2, "type", u8),
                    (3, "inhibit", u16),
                    (5, "event timer", u16),
                ],
            )
        )
        od.add_object(
            _record(
                f"TPDO{i + 1} mapping",
                0x1A00 + i,
                [(0, "count", u8)] + [(s, f"entry {s}", u32) for s in range(1, 9)],
            )
        )
    od.add_object(_var("Controlword", 0x6040, 0, u16))
    od.add_object(_var("Statusword", 0x6041, 0, u16, "ro"))
    od.add_object(_var("Modes of operation", 0x6060, 0, datatypes.INTEGER8))
    for index, name in (
        (0x606C, "Velocity actual"),
        (0x6064, "Position actual"),
        (0x60FF, "Target velocity"),
    ):
        od.add_object(_record(name, index, [(0, "count", u8), (1, "left", i32), (2, "right", i32)]))
    return od


@pytest.fixture
def channel() -> str:
    return f"xc-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def emulator(channel: str) -> Iterator[DriveEmulator]:
    """Our ZLAC8015D emulator, stepped in real time by a thread."""
    emu = DriveEmulator(
        open_bus(CanBusConfig("virtual", channel, 500_000)), 1, "zlac8015d", velocity_noise_rpm=0
    )
    stop = threading.Event()

    def run() -> None:
        last = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            emu.step(now - last)
            last = now
            time.sleep(0.0005)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    yield emu
    stop.set()
    t.join(2)
    emu.shutdown()


@pytest.fixture
def network(channel: str) -> Iterator[canopen.Network]:
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    yield net
    net.disconnect()


def test_canopen_master_against_our_emulator(emulator, network):
    node = canopen.RemoteNode(1, zlac_od())
    network.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 1.0
    # SDO expedited upload / download, decoded by canopen
    assert node.sdo.upload(0x1000, 0) == struct.pack("<I", 0x00020192)
    node.sdo.download(0x1017, 0, struct.pack("<H", 50))
    assert emulator.read(0x1017) == 50
    node.nmt.wait_for_heartbeat(timeout=1.0)
    assert node.nmt.state == "PRE-OPERATIONAL"
    # aborts: canopen raises with our codes
    with pytest.raises(canopen.SdoAbortedError) as exc:
        node.sdo.upload(0x2FFF, 0)
    assert exc.value.code == 0x06020000
    with pytest.raises(canopen.SdoAbortedError) as exc:
        node.sdo.download(0x6041, 0, b"\x00\x00")
    assert exc.value.code == 0x06010002
    # canopen's PDO mapping procedure against our PDO objects
    node.tpdo.read(from_od=False)
    tpdo = node.tpdo[2]
    tpdo.clear()
    tpdo.add_variable(0x606C, 1)
    tpdo.add_variable(0x606C, 2)
    tpdo.add_variable(0x6041, 0)
    tpdo.cob_id = 0x281
    tpdo.trans_type = 255
    tpdo.event_timer = 10
    tpdo.enabled = True
    with pytest.raises(canopen.SdoAbortedError) as exc:  # 80 bits do not fit 8 bytes
        tpdo.save()
    assert exc.value.code == 0x06040042
    tpdo.clear()
    tpdo.add_variable(0x606C, 1)
    tpdo.add_variable(0x6041, 0)
    tpdo.enabled = True
    tpdo.save()
    assert emulator.read(0x1A01, 0) == 2
    assert emulator.read(0x1A01, 1) == 0x606C0120
    assert emulator.read(0x1801, 5) == 10
    # NMT by canopen, enable and run by SDO
    node.sdo.download(0x6060, 0, b"\x03")
    node.nmt.state = "OPERATIONAL"
    for cw in (0x06, 0x07, 0x0F):
        node.sdo.download(0x6040, 0, struct.pack("<H", cw))
    node.sdo["Target velocity"]["left"].raw = 100
    node.sdo["Target velocity"]["right"].raw = -50
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        tpdo.wait_for_reception(timeout=1.0)
        if tpdo[0].raw == 1000 and emulator.read(0x606C, 2) == -500:
            break
    assert tpdo[0].raw == 1000  # 100 rpm in 0.1 rpm units
    assert node.sdo["Velocity actual"]["right"].raw == -500  # signed, over SDO
    assert co.cia402_state(tpdo[1].raw) == co.Cia402State.OPERATION_ENABLED
    assert emulator.nmt == co.NmtState.OPERATIONAL


def test_our_sdo_client_and_decoders_against_canopen_local_node(network, channel):
    od = zlac_od()
    local = canopen.LocalNode(5, od)
    network.add_node(local)
    local.nmt.state = "PRE-OPERATIONAL"
    bus = open_bus(CanBusConfig("virtual", channel, 500_000))
    try:
        node = NodeConfig(
            5, "zlac8015d", {1: ChannelConfig("front_left"), 2: ChannelConfig("front_right", True)}
        )
        ds = DriveSet(bus, replace(DrivesConfig(), nodes=(node,), sdo_timeout_ms=1000))
        local.sdo[0x1000].raw = 0x00020192
        assert ds.sdo_read(5, 0x1000) == 0x00020192
        ds.sdo_write(5, 0x1017, 0, 250, 2)
        assert local.sdo[0x1017].raw == 250
        ds.sdo_write(5, 0x60FF, 2, -1234, 4, signed=True)
        assert local.sdo["Target velocity"]["right"].raw == -1234
        assert ds.sdo_read(5, 0x60FF, 2, signed=True) == -1234
        with pytest.raises(co.SdoAbortError) as exc:
            ds.sdo_read(5, 0x2FFF)
        assert exc.value.code == 0x06020000 and exc.value.node_id == 5
        with pytest.raises(co.SdoAbortError) as exc:
            ds.sdo_read(5, 0x606C, 7)
        assert exc.value.code == 0x06090011
        with pytest.raises(co.SdoAbortError) as exc:
            ds.sdo_write(5, 0x1017, 0, 1, 4)  # 4 bytes into UNSIGNED16
        assert exc.value.code == 0x06070010
        # our NMT frame understood by canopen's NMT slave
        ds.link.send(co.encode_nmt(co.NmtCommand.START, 5))
        deadline = time.monotonic() + 1.0
        while local.nmt.state != "OPERATIONAL" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert local.nmt.state == "OPERATIONAL"
        # canopen's heartbeat and EMCY producers decoded by us
        local.nmt.start_heartbeat(20)
        local.emcy.send(0x2310, 0x03, b"\x02")
        deadline = time.monotonic() + 1.0
        node = ds.nodes[5]
        while time.monotonic() < deadline and (node.last_emcy is None or node.nmt_state is None):
            ds.poll(time.monotonic())
            time.sleep(0.005)
        local.nmt.stop_heartbeat()
        assert node.nmt_state == co.NmtState.OPERATIONAL
        assert node.last_emcy == co.Emcy(0x2310, 0x03, b"\x02\x00\x00\x00\x00")
        assert ds.counters["malformed"] == 0
    finally:
        bus.shutdown()

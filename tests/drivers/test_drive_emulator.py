"""The drive emulator on its own: CiA 301 behaviour seen from a raw python-can bus."""

from __future__ import annotations

import uuid

import can
import pytest

from drivers import canopen_codec as co
from drivers.canbus import open_bus, to_message
from drivers.drive_config import CanBusConfig
from sim_hw.drives import DriveEmulator


@pytest.fixture
def pair():
    cfg = CanBusConfig("virtual", f"emu-{uuid.uuid4().hex[:6]}", 500_000)
    host, dev = open_bus(cfg), open_bus(cfg)
    emu = DriveEmulator(dev, 3, "cia402", counts_per_rev=2000, boot_delay_s=0.05)
    yield host, emu
    host.shutdown()
    emu.shutdown()


def frames(bus: can.BusABC) -> list[tuple[int, bytes]]:
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append((m.arbitration_id, bytes(m.data)))
    return out


def sdo(host, emu, frame: co.CanFrame) -> co.SdoMessage:
    host.send(to_message(frame))
    emu.step(0.001)
    (resp,) = [d for i, d in frames(host) if i == 0x583]
    return co.decode_sdo_response(resp)


def write(host, emu, index, sub, value, size, signed=False):
    data = co.encode_value(value, size, signed)
    return sdo(host, emu, co.encode_sdo_download_request(3, index, sub, data))


def test_boot_late_then_heartbeat_period(pair):
    host, emu = pair
    for _ in range(49):
        emu.step(0.001)
    assert frames(host) == [] and not emu.booted
    emu.step(0.001)
    assert frames(host) == [(0x703, b"\x00")]
    assert write(host, emu, co.OD_PRODUCER_HEARTBEAT, 0, 25, 2).kind == co.SdoKind.DOWNLOAD
    got = []
    for k in range(1, 101):
        emu.step(0.001)
        got += [k for i, d in frames(host) if i == 0x703 and d == b"\x7f"]
    assert got == [25, 50, 75, 100]


def test_pdo_rules_sync_and_bad_rpdo(pair):
    host, emu = pair
    emu.step(0.06)
    frames(host)
    # mapping a PDO that is still valid is refused, as is an unmappable object
    assert write(host, emu, co.OD_TPDO_MAP, 0, 0, 1).abort_code == co.ABORT_DEVICE_STATE
    assert (
        write(host, emu, co.OD_TPDO_COMM, 1, 0x183 | co.PDO_COB_INVALID, 4).kind
        == co.SdoKind.DOWNLOAD
    )
    assert write(host, emu, co.OD_TPDO_MAP, 0, 0, 1).kind == co.SdoKind.DOWNLOAD
    entry = co.PdoEntry(co.OD_PROFILE_ACCEL, 0, 32).mapping_value
    assert write(host, emu, co.OD_TPDO_MAP, 1, entry, 4).abort_code == co.ABORT_NOT_MAPPABLE
    entry = co.PdoEntry(co.OD_POSITION_ACTUAL, 0, 32).mapping_value
    assert write(host, emu, co.OD_TPDO_MAP, 1, entry, 4).kind == co.SdoKind.DOWNLOAD
    assert write(host, emu, co.OD_TPDO_MAP, 0, 1, 1).kind == co.SdoKind.DOWNLOAD
    assert write(host, emu, co.OD_TPDO_COMM, 2, 2, 1).kind == co.SdoKind.DOWNLOAD  # every 2nd SYNC
    assert write(host, emu, co.OD_TPDO_COMM, 1, 0x183, 4).kind == co.SdoKind.DOWNLOAD
    host.send(to_message(co.encode_nmt(co.NmtCommand.START, 3)))
    emu.step(0.001)
    tpdos = []
    for _ in range(6):
        host.send(to_message(co.encode_sync()))
        emu.step(0.001)
        tpdos += [d for i, d in frames(host) if i == 0x183]
    assert tpdos == [bytes(4)] * 3
    # an RPDO of the wrong length is not applied: EMCY 0x8210 (PDO length error)
    host.send(to_message(co.CanFrame(0x203, b"\x0f")))  # controlword needs 2 bytes
    emu.step(0.001)
    emcy = [co.decode_emcy(d) for i, d in frames(host) if i == 0x083]
    assert [e.error_code for e in emcy] == [0x8210]
    assert emu.read(co.OD_CONTROLWORD) == 0


def test_nmt_reset_reboots_and_stopped_is_silent(pair):
    host, emu = pair
    emu.step(0.06)
    write(host, emu, co.OD_PRODUCER_HEARTBEAT, 0, 10, 2)
    host.send(to_message(co.encode_nmt(co.NmtCommand.STOP, 0)))
    emu.step(0.001)
    frames(host)
    host.send(to_message(co.encode_sdo_upload_request(3, co.OD_DEVICE_TYPE, 0)))
    for _ in range(20):
        emu.step(0.001)
    got = frames(host)
    assert (0x703, b"\x04") in got and all(i == 0x703 for i, _ in got)  # heartbeat only
    host.send(to_message(co.encode_nmt(co.NmtCommand.RESET_COMMUNICATION, 3)))
    emu.step(0.001)
    assert frames(host) == [(0x703, b"\x00")]
    assert emu.nmt == co.NmtState.PRE_OPERATIONAL
    assert emu.read(co.OD_PRODUCER_HEARTBEAT) == 0  # back to defaults


def test_a_remapped_tpdo_sends_its_new_layout(pair):
    """The emulator keeps each PDO map as read from its object dictionary; a remap by SDO
    while the PDO is disabled takes effect at the next transmission."""
    host, emu = pair
    emu.step(0.06)
    host.send(to_message(co.encode_nmt(co.NmtCommand.START, 3)))
    emu.step(0.001)
    assert write(host, emu, co.OD_TPDO_COMM, 2, 1, 1).kind == co.SdoKind.DOWNLOAD  # every SYNC

    def one_tpdo() -> bytes:
        host.send(to_message(co.encode_sync()))
        emu.step(0.001)
        (data,) = [d for i, d in frames(host) if i == 0x183]
        return data

    before = one_tpdo()
    assert len(before) == 2 + 4  # the default map: statusword and position
    assert (
        write(host, emu, co.OD_TPDO_COMM, 1, 0x183 | co.PDO_COB_INVALID, 4).kind
        == co.SdoKind.DOWNLOAD
    )
    assert write(host, emu, co.OD_TPDO_MAP, 0, 0, 1).kind == co.SdoKind.DOWNLOAD
    entry = co.PdoEntry(co.OD_STATUSWORD, 0, 16).mapping_value
    assert write(host, emu, co.OD_TPDO_MAP, 1, entry, 4).kind == co.SdoKind.DOWNLOAD
    assert write(host, emu, co.OD_TPDO_MAP, 0, 1, 1).kind == co.SdoKind.DOWNLOAD
    assert write(host, emu, co.OD_TPDO_COMM, 1, 0x183, 4).kind == co.SdoKind.DOWNLOAD
    after = one_tpdo()
    assert after == before[:2]  # statusword only

"""The emulators' bus (sim_hw.drives.FrameBus): delivers what python-can's virtual bus does."""

from __future__ import annotations

import uuid

import can
import pytest

from drivers.drive_config import CanBusConfig
from sim_hw.drives import FrameBus, SimDrives, open_emulator_bus

FIELDS = ("arbitration_id", "data", "dlc", "is_extended_id", "is_remote_frame", "is_error_frame",
          "is_fd", "is_rx", "channel")  # fmt: skip


def _frames() -> list[can.Message]:
    return [
        can.Message(arbitration_id=0x181, data=b"\x07\x00\x10\x27", is_extended_id=False),
        can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False),
        can.Message(arbitration_id=0x80, data=b"", is_extended_id=False),
    ]


def test_frame_bus_delivers_as_the_virtual_bus_does():
    channel = f"fb-{uuid.uuid4().hex[:6]}"
    ours = FrameBus(channel=channel)
    theirs = can.Bus(interface="virtual", channel=channel)  # the python-can sender
    ctl, tap = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    try:
        got = {}
        for name, sender in (("ours", ours), ("theirs", theirs)):
            for m in _frames():
                sender.send(m)
            got[name] = [[ctl.recv(timeout=1.0) for _ in range(3)],
                         [tap.recv(timeout=1.0) for _ in range(3)]]  # fmt: skip
        assert ctl.recv(timeout=0.0) is None and tap.recv(timeout=0.0) is None
        for a, b in zip(got["ours"], got["theirs"], strict=True):
            for ma, mb in zip(a, b, strict=True):
                assert [getattr(ma, f) for f in FIELDS] == [getattr(mb, f) for f in FIELDS]
        # two receivers: each has its own frame object (one is the sent one, one a copy)
        assert all(x is not y for x, y in zip(*got["ours"], strict=True))
        # what the others sent reaches ours, in order, once; its own frames do not come back
        assert [m.arbitration_id for m in ours.drain()] == [0x181, 0x701, 0x80]
        assert ours.drain() == []
        ctl.send(can.Message(arbitration_id=0x201, data=b"\x01\x02", is_extended_id=False))
        (m,) = ours.drain()
        assert (m.arbitration_id, bytes(m.data), m.is_rx) == (0x201, b"\x01\x02", True)
    finally:
        for b in (ours, theirs, ctl, tap):
            b.shutdown()
    with pytest.raises(can.CanOperationError):
        ours.send(_frames()[0])


def test_the_emulators_open_a_frame_bus_on_a_virtual_channel_only():
    virtual = CanBusConfig("virtual", f"fb-{uuid.uuid4().hex[:6]}", 500_000)
    bus = open_emulator_bus(virtual)
    try:
        assert isinstance(bus, FrameBus)
    finally:
        bus.shutdown()
    bus = open_emulator_bus(virtual, receive_own_messages=True)  # asked for more: python-can's
    try:
        assert type(bus) is not FrameBus and bus.receive_own_messages
    finally:
        bus.shutdown()
    from dataclasses import replace

    from drivers.drive_config import DrivesConfig

    drives = SimDrives(replace(DrivesConfig(), can=virtual))
    try:
        assert isinstance(drives.bus.bus, FrameBus)
    finally:
        drives.shutdown()

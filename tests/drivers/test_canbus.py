"""open_bus: any python-can interface by configuration; real-time mode against the emulators."""

from __future__ import annotations

import time
import uuid
from dataclasses import replace

import can
import pytest

from drivers import canbus
from drivers.drive_config import CanBusConfig, ChannelConfig, DrivesConfig, NodeConfig
from drivers.motors import DriveSet
from sim_hw.drives import SimDrives


def test_open_bus_passes_interface_through(monkeypatch):
    seen = {}

    def fake_bus(**kwargs):
        seen.update(kwargs)
        return "bus"

    monkeypatch.setattr(canbus.can, "Bus", fake_bus)
    assert canbus.open_bus(CanBusConfig("pcan", "PCAN_USBBUS1", 250_000)) == "bus"
    assert seen == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 250_000}
    seen.clear()
    canbus.open_bus(CanBusConfig("socketcan", "can0", 500_000))
    assert seen == {"interface": "socketcan", "channel": "can0"}  # bitrate is ip link's
    seen.clear()
    canbus.open_bus(CanBusConfig("virtual", "x", 500_000))
    assert seen == {"interface": "virtual", "channel": "x", "receive_own_messages": False}


def test_open_bus_virtual_round_trip():
    cfg = CanBusConfig("virtual", f"ob-{uuid.uuid4().hex[:6]}", 500_000)
    a, b = canbus.open_bus(cfg), canbus.open_bus(cfg)
    try:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        msg = b.recv(timeout=1.0)
        assert msg.arbitration_id == 0x123 and a.recv(timeout=0.0) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_real_time_start_and_drive():
    """No lockstep: the emulators run in a thread, the DriveSet blocks in bus.recv."""
    cfg = replace(
        DrivesConfig(), can=CanBusConfig("virtual", f"rt-{uuid.uuid4().hex[:6]}", 500_000)
    )
    sim = SimDrives(cfg)
    stop = sim.run_realtime()
    bus = canbus.open_bus(cfg.can)
    try:
        ds = DriveSet.from_config(cfg, bus)
        t0 = time.monotonic()
        ds.start(timeout_s=3.0)
        assert time.monotonic() - t0 < 2.0
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ds.command(0.3, 0.3)
            ds.poll(time.monotonic())
            time.sleep(0.01)
        assert ds.health().ok, ds.health().detail
        assert sim.side_speeds_mps()[0] == pytest.approx(ds.units.rpm_to_mps(19), rel=0.02)
        ds.stop()
    finally:
        stop.set()
        time.sleep(0.01)
        bus.shutdown()
        sim.shutdown()


class _BrokenBus:
    def recv(self, timeout=None):
        raise can.CanOperationError("Network is down")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("No buffer space available")


def test_bus_errors_are_counted_not_raised():
    node = NodeConfig(
        1, "zlac8015d", {1: ChannelConfig("front_left"), 2: ChannelConfig("front_right", True)}
    )
    ds = DriveSet(_BrokenBus(), replace(DrivesConfig(), nodes=(node,)))
    ds.started = True
    ds.heartbeat.on = True
    assert ds.poll(0.0) == []
    ds.command(0.1, 0.1)
    assert ds.counters["rx_errors"] == 1
    assert ds.counters["tx_errors"] == 2  # our heartbeat and the RPDO
    assert not ds.health(0.0).ok


def test_shared_bus_delivers_like_a_real_bus():
    """The emulators' one bus object: an outside frame reaches every port once, a port's
    frame reaches the bus and its siblings but not itself; the bus closes with its last port."""
    from sim_hw.drives import SharedBus

    cfg = CanBusConfig("virtual", f"sb-{uuid.uuid4().hex[:6]}", 500_000)
    outside = canbus.open_bus(cfg)
    shared = SharedBus(canbus.open_bus(cfg))
    p1, p2, p3 = shared.port(), shared.port(), shared.port()
    try:
        for i in range(3):
            outside.send(
                can.Message(arbitration_id=0x600 + i, data=bytes([i]), is_extended_id=False)
            )
        assert [p2.recv().arbitration_id for _ in range(3)] == [0x600, 0x601, 0x602]
        assert p2.recv() is None
        assert [m.arbitration_id for m in (p1.recv(), p1.recv(), p1.recv())] == [
            0x600,
            0x601,
            0x602,
        ]
        p1.send(can.Message(arbitration_id=0x181, data=b"\x07", is_extended_id=False))
        assert outside.recv(timeout=1.0).arbitration_id == 0x181
        assert p1.recv() is None  # no echo to the sender
        got3 = [p3.recv() for _ in range(4)]
        assert [m.arbitration_id for m in got3] == [0x600, 0x601, 0x602, 0x181]
        assert p2.recv().data == b"\x07" and p2.recv() is None
        p1.shutdown()
        p2.shutdown()
        outside.send(can.Message(arbitration_id=0x77F, data=b"\x05", is_extended_id=False))
        assert p3.recv().arbitration_id == 0x77F  # still open for the last port
        p3.shutdown()
        with pytest.raises(can.CanOperationError):
            shared.bus.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
    finally:
        outside.shutdown()

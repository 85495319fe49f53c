"""A drive node fed frame by frame, its health, and what the drive set writes to set it up."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from drivers import canopen_codec as co
from drivers.cia402.health import drives_health, dropout_reason, node_health
from drivers.cia402.heartbeat import HeartbeatWatch
from drivers.cia402.node import DriveNode
from drivers.cia402.pdo import SdoWrite
from drivers.cia402.setup import setup_writes
from drivers.drive_config import BladeConfig, DrivesConfig
from drivers.drive_profiles import CIA402, ZLAC8015D

CFG = DrivesConfig()  # two ZLAC8015D, r = 0.15 m, right motors mirrored


def front_node() -> DriveNode:
    wheels = tuple(c for c in CFG.wheel_channels if c.node_id == 1)
    return DriveNode(1, ZLAC8015D, wheels, HeartbeatWatch(0.5))


def tpdo(node: DriveNode, number: int, *values: int) -> bytes:
    return co.pack_pdo(node.tpdo_maps[number], values)


def test_feedback_becomes_wheel_states_with_the_wheel_signs():
    n = front_node()
    n.on_tpdo(2, tpdo(n, 2, 250, -250), now=1.0)  # 25.0 rpm and -25.0 rpm (0.1 rpm units)
    n.on_tpdo(3, tpdo(n, 3, 1000, -1000), now=1.0)
    left, right = n.wheel_states(1.02, CFG.units)
    v = 25.0 * 2 * math.pi * 0.15 / 60  # 0.3927 m/s
    assert (left.wheel, left.channel, left.node_id) == ("front_left", 1, 1)
    assert left.velocity_mps == pytest.approx(v) and left.position_counts == 1000
    assert right.wheel == "front_right" and right.channel == 2
    assert right.velocity_mps == pytest.approx(v) and right.position_counts == 1000  # mirrored
    assert left.stamp_s == 1.02 and n.last_feedback_s == 1.0
    assert n.wheel_states(1.04, CFG.units) == []  # nothing new since


def test_position_sign_wraps_like_the_counter():
    n = front_node()
    n.on_tpdo(3, tpdo(n, 3, 5, -(1 << 31)), now=0.0)
    _, right = n.wheel_states(0.0, CFG.units)
    assert right.position_counts == -(1 << 31)  # -(-2^31) wraps back in INTEGER32


def test_statusword_faults_bad_frames_and_unmapped_pdos():
    n = front_node()
    n.on_tpdo(1, tpdo(n, 1, 0x0237), now=0.5)
    assert n.state == co.Cia402State.OPERATION_ENABLED and n.last_feedback_s is None
    n.on_tpdo(1, tpdo(n, 1, 0x0218), now=0.6)
    n.on_tpdo(1, tpdo(n, 1, 0x0218), now=0.7)
    assert n.fault and n.errors["faults"] == 1
    with pytest.raises(co.FrameError, match="PDO of 8 bytes expected"):
        n.on_tpdo(2, b"\x01\x02\x03", now=0.8)
    n.on_tpdo(4, b"", now=0.8)
    assert n.errors["unmapped_pdo"] == 1 and not n.fresh


def test_heartbeats_boot_ups_and_emcy():
    n = front_node()
    n.on_heartbeat(co.NmtState.BOOTUP, 0.0, running=False)
    assert n.alive and n.nmt_state == co.NmtState.PRE_OPERATIONAL and not n.rebooted
    n.on_heartbeat(co.NmtState.OPERATIONAL, 0.1, running=True)
    assert n.heartbeat.last_s == 0.1 and n.nmt_state == co.NmtState.OPERATIONAL
    n.on_heartbeat(co.NmtState.BOOTUP, 0.2, running=True)
    assert n.rebooted and n.errors["bootups"] == 2
    n.on_emcy(co.Emcy(0x2310, 0x03), 0.3)
    n.on_emcy(co.Emcy(0, 0), 0.4)
    assert n.errors["emcy"] == 1 and n.errors["emcy_reset"] == 1 and n.last_emcy_s == 0.4


def running_node(now: float) -> DriveNode:
    n = front_node()
    n.on_heartbeat(co.NmtState.OPERATIONAL, now, running=True)
    n.on_tpdo(1, tpdo(n, 1, 0x0237), now)
    n.on_tpdo(2, tpdo(n, 2, 0, 0), now)
    return n


def test_health_of_a_running_node_and_the_reasons_it_drops_out():
    kw = dict(timeout_s=0.5, holding=True, holding_since_s=0.0)
    n = running_node(1.0)
    h = node_health(n, 1.2, started=True, **kw)
    assert h.ok and not h.dropped_out and h.feedback_age_s == pytest.approx(0.2)
    assert h.heartbeat_age_s == pytest.approx(0.2) and h.statusword == 0x0237
    assert not node_health(n, 1.2, started=False, **kw).ok
    h = node_health(n, 1.6, started=True, **kw)
    assert not h.ok and h.dropout_reason == "no feedback for 600 ms"
    assert dropout_reason(n, 1.6, timeout_s=0.5, holding=False, holding_since_s=0.0) == ""
    silent = front_node()
    silent.on_heartbeat(co.NmtState.OPERATIONAL, 0.0, running=True)
    assert dropout_reason(silent, 0.4, **kw) == ""
    assert dropout_reason(silent, 0.7, **kw) == "no feedback in the 700 ms since enabled"
    n.on_tpdo(1, tpdo(n, 1, 0x0240), 1.3)
    assert dropout_reason(n, 1.3, **kw) == "switch_on_disabled"
    n.on_heartbeat(co.NmtState.PRE_OPERATIONAL, 1.3, running=True)
    assert dropout_reason(n, 1.3, **kw) == "nmt pre_operational"


def test_drives_health_detail_names_the_bad_nodes():
    ok = node_health(
        running_node(1.0), 1.1, started=True, timeout_s=0.5, holding=True, holding_since_s=0.0
    )
    bad_node = running_node(0.0)
    bad_node.on_emcy(co.Emcy(0x2310, 0x03), 0.1)
    bad_node.heartbeat.expired(1.1)
    bad = node_health(bad_node, 1.1, started=True, timeout_s=0.5, holding=True, holding_since_s=0.0)
    report = drives_health([ok, bad], 1.1, timeout_s=0.5, counters={"tx_frames": 7})
    assert not report.ok and report.counters == {"tx_frames": 7}
    assert report.detail == (
        "node 1: OPERATION_ENABLED nmt OPERATIONAL heartbeat lost "
        "(left operation enabled by itself) feedback stale EMCY 0x2310"
    )
    assert drives_health([ok], 1.1, timeout_s=0.5, counters={}).ok


def test_setup_writes_of_the_shipped_front_drive():
    writes = setup_writes(CFG, 1, ZLAC8015D)
    assert writes[:4] == [
        SdoWrite(0x1017, 0, 100, 2),  # drive heartbeat: timeout 500 ms / 5
        SdoWrite(0x1016, 1, (127 << 16) | 300, 4),  # our heartbeat, 3 x 100 ms
        SdoWrite(0x6007, 0, 3, 2, signed=True),  # quick stop when it is lost
        SdoWrite(0x6060, 0, 3, 1, signed=True),  # profile velocity
    ]
    # 0.5 and 1.0 m/s^2 at a 0.15 m wheel: 31.83 and 63.66 rpm/s, ZLAC ramps in ms per 1000 rpm
    assert writes[4:10] == [
        SdoWrite(0x6083, 1, 31416, 4),
        SdoWrite(0x6084, 1, 15708, 4),
        SdoWrite(0x60FF, 1, 0, 4, signed=True),
        SdoWrite(0x6083, 2, 31416, 4),
        SdoWrite(0x6084, 2, 15708, 4),
        SdoWrite(0x60FF, 2, 0, 4, signed=True),
    ]
    # RPDO1 6, TPDO1 7, RPDO2 7, TPDO2 8, RPDO3 1, TPDO3 8, RPDO4 1, TPDO4 1
    assert len(writes) == 10 + 39
    assert writes[-1] == SdoWrite(0x1803, 1, 0x80000481, 4)  # TPDO4 left off


def test_setup_writes_follow_the_section():
    cfg = replace(
        CFG,
        drive_heartbeat_timeout_ms=1000,
        consumer_heartbeat_ms=250,
        controller_node_id=100,
        feedback_period_ms=10,
        blade=BladeConfig(node_id=20),
    )
    writes = setup_writes(cfg, 20, CIA402, blade=True)
    assert writes[0] == SdoWrite(0x1017, 0, 200, 2)  # 1000 ms / 5
    assert writes[1] == SdoWrite(0x1016, 1, (100 << 16) | 250, 4)
    assert writes[4] == SdoWrite(0x6083, 0, 204800, 4)  # the blade: 3000 rpm/s x 4096 / 60
    assert SdoWrite(0x1800 + 1, 5, 10, 2) in writes  # the event timer of TPDO2

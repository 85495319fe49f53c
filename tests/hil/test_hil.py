"""mower-sim and mower-ctl as two processes on vcan, with candump as the witness (issue 8).

Wall-clock expectations are controller-time values times the dilation factor K
(``MOWER_TIME_SCALE``); no safety bound is loosened, only the clock is slower.
"""

from __future__ import annotations

import struct

import pytest

from drivers import canopen_codec as co
from tests.hil.harness import Frame, HilRun, median_period, times

pytestmark = pytest.mark.hil

NODES = (1, 2)
CTL_HB = co.HEARTBEAT_BASE + 127  # 0x77F
HB_PERIOD_S = 0.1  # controller_heartbeat_ms and the drives' producer period (500 ms / 5)
PDO_PERIOD_S = 0.02  # the loop's control rate (RPDO2) and the drives' TPDO event timer
CONSUMER_TIMEOUT_S = 0.3  # 3 x our heartbeat: the drives' consumer heartbeat time
# the controller's "stopped" speed (app.STOPPED_SPEED_MPS, 0.02 m/s) on a 0.15 m wheel in the
# zlac8015d's velocity units of 0.1 rpm: 0.02 / (2 pi 0.15) x 60 x 10 = 12.7
AT_REST_DECI_RPM = 13
SIM_RUN_S = 90.0  # paper field 1 takes about 50 s of controller time


def _report(run: HilRun, summary: dict) -> None:
    print(
        f"\nHIL {run.workdir.name}: time scale K={run.k:g}; sim {summary['sim_time_s']:.1f} s "
        f"in {summary['wall_time_s']:.1f} s wall; exit {summary['exit']}; reached goal "
        f"{summary['reached_goal']}; final s,d {summary['final_pose']['s_m']:.2f},"
        f"{summary['final_pose']['d_m']:+.2f}; collisions {len(summary['collisions'])}; "
        f"max lag {summary['max_lag_ms']:.0f} ms"
    )


def _rate_ok(frames: list[Frame], can_id: int, period_s: float, k: float, tol: float) -> float:
    ts = times(frames, can_id)
    assert len(ts) > 10, f"0x{can_id:03X}: {len(ts)} frames"
    p = median_period(ts)
    assert abs(p - period_s * k) <= tol * period_s * k, (
        f"0x{can_id:03X}: median period {1e3 * p:.1f} ms, want {1e3 * period_s * k:.1f} ms"
    )
    return p


def _targets(f: Frame) -> tuple[int, int]:
    return struct.unpack("<ii", f.data[:8])


def _check_common_rates(frames: list[Frame], k: float) -> None:
    _rate_ok(frames, CTL_HB, HB_PERIOD_S, k, 0.25)
    for n in NODES:
        _rate_ok(frames, co.HEARTBEAT_BASE + n, HB_PERIOD_S, k, 0.25)
        _rate_ok(frames, co.rpdo_cob_id(2, n), PDO_PERIOD_S, k, 0.35)
        _rate_ok(frames, co.tpdo_cob_id(2, n), PDO_PERIOD_S, k, 0.35)


def test_paper_field_1_reaches_goal(hil_dir):
    run = HilRun(hil_dir, duration_s=SIM_RUN_S)
    try:
        run.start()
        rc = run.procs["ctl"].wait(run.k * SIM_RUN_S + 400)
        summary = run.wait_sim(run.k * 10 + 30)
    finally:
        frames = run.close()
    _report(run, summary)
    assert rc == 0, run.log("ctl")
    assert summary["reached_goal"], summary["final_pose"]
    assert summary["collisions"] == []
    assert summary["row_crossings"] == 0
    _check_common_rates(frames, run.k)
    # never a heartbeat gap the drives' consumer time would notice (start-up included)
    hb = times(frames, CTL_HB)
    gap = max(b - a for a, b in zip(hb, hb[1:], strict=False))
    assert gap < CONSUMER_TIMEOUT_S * run.k, f"controller heartbeat gap {gap:.2f} s wall"
    # the pose filter used the RTK fixes (a drifted filter refused most of them once)
    c = run.fusion_counters()
    used, refused = c.get("gnss_accepted", 0), c.get("gnss_rejected", 0)
    print(f"HIL fusion: {c}")
    assert used > 100 and refused <= 0.05 * (used + refused), c
    assert "gnss_reset" not in c, c
    # the controller ended the mission: zero targets, then its heartbeat stops for good
    for n in NODES:
        last = [f for f in frames if f.can_id == co.rpdo_cob_id(2, n)][-1]
        assert _targets(last) == (0, 0)
    # the robot was at rest when the NMT stop of both nodes came: every channel's last
    # velocity reading before it under the controller's "stopped" speed, and a zero target
    # sent to each node before it; from the NMT stop on only zero targets and no heartbeat
    # (the last heartbeat may precede the last slow-down command: it is due once a period)
    stops = [f for f in frames if f.can_id == 0 and f.data[:1] == bytes([co.NmtCommand.STOP])]
    assert {f.data[1] for f in stops} == set(NODES)
    t_stop = stops[0].t
    for n in NODES:
        before = [f for f in frames if f.t < t_stop]
        vel = [f for f in before if f.can_id == co.tpdo_cob_id(2, n)][-1]
        assert all(abs(v) < AT_REST_DECI_RPM for v in _targets(vel)), (n, _targets(vel))
        rpdo = [f for f in before if f.can_id == co.rpdo_cob_id(2, n)]
        assert _targets(rpdo[-1]) == (0, 0), (n, _targets(rpdo[-1]))
    rpdo = [f for f in frames if f.can_id in (co.rpdo_cob_id(2, 1), co.rpdo_cob_id(2, 2))]
    assert all(_targets(f) == (0, 0) for f in rpdo if f.t >= t_stop)
    assert times(frames, CTL_HB)[-1] < t_stop


def _fault_run(hil_dir, fault: str, t_fault_s: float) -> tuple[HilRun, dict, list[Frame]]:
    run = HilRun(hil_dir, faults=(f"{fault}@{t_fault_s:g}",), duration_s=t_fault_s + 30)
    try:
        run.start()
        summary = run.wait_sim(run.k * (t_fault_s + 40) + 400)
        run.stop_controller(run.k * 5 + 5)
    finally:
        frames = run.close()
    _report(run, summary)
    assert summary["exit"] == "still", summary["exit"]
    assert summary["moved"]
    assert not summary["reached_goal"]
    assert summary["collisions"] == []
    assert summary["row_crossings"] == 0
    assert abs(summary["final_pose"]["speed_mps"]) < 0.01
    # stopped soon after the fault: timeout + deceleration from cruise speed (+ margin)
    assert t_fault_s <= summary["still_since_s"] <= t_fault_s + 2.5, summary["still_since_s"]
    return run, summary, frames


def test_lidar_silence_stops(hil_dir):
    run, summary, frames = _fault_run(hil_dir, "lidar-silence", 6.0)
    # the controller stayed alive and commands zero speed
    assert times(frames, CTL_HB)
    for n in NODES:
        rp = [f for f in frames if f.can_id == co.rpdo_cob_id(2, n)]
        assert rp and _targets(rp[-1]) == (0, 0)
    moving = [f for f in frames if f.can_id == 0x301 and _targets(f) != (0, 0)]
    assert moving, "never commanded a speed"


def test_drive_heartbeat_loss_stops(hil_dir):
    run, summary, frames = _fault_run(hil_dir, "drive-heartbeat", 6.0)
    hb1 = times(frames, co.HEARTBEAT_BASE + 1)
    t_cut = hb1[-1]
    assert times(frames, co.HEARTBEAT_BASE + 2)[-1] > t_cut + 1.0 * run.k  # node 2 lives on
    # the controller's reaction: quick stop (controlword 0x0002) within its heartbeat timeout
    qs = [
        f
        for f in frames
        if f.can_id in (co.rpdo_cob_id(1, 1), co.rpdo_cob_id(1, 2))
        and f.t > t_cut
        and struct.unpack("<H", f.data[:2])[0] == int(co.Controlword.QUICK_STOP)
    ]
    assert qs, "no quick stop controlword after node 1 went silent"
    assert qs[0].t - t_cut <= (0.5 + 0.2) * run.k + 0.5, qs[0].t - t_cut
    ev1 = [e["what"] for e in summary["drives"]["1"]["events"]]
    assert "disconnected" in ev1


def test_killed_controller_drives_quick_stop(hil_dir):
    run = HilRun(hil_dir, duration_s=SIM_RUN_S)
    try:
        run = run.start_until_s(3.0, run.k * 40 + 400)
        s_kill = run.sim_status()[1]
        run.kill_controller()
        summary = run.wait_sim(run.k * 20 + 30)
    finally:
        frames = run.close()
    _report(run, summary)
    # mower-sim's truth: both drives lost our heartbeat and quick-stopped by themselves
    for n in NODES:
        ev = [e["what"] for e in summary["drives"][str(n)]["events"]]
        assert "consumer_heartbeat_lost" in ev, ev
        assert "quick_stop" in ev, ev
        assert ev.index("consumer_heartbeat_lost") <= ev.index("quick_stop")
        # quick stop active, then (quick-stop option code) switch on disabled once still
        assert summary["drives"][str(n)]["cia402"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED")
    assert summary["exit"] == "still"
    assert abs(summary["final_pose"]["speed_mps"]) < 0.01
    assert not summary["reached_goal"]
    assert summary["collisions"] == []
    assert summary["final_pose"]["s_m"] - s_kill < 2.0
    # candump's witness: our heartbeat ends at the kill; each drive sends EMCY 0x8130
    # (heartbeat loss) after its consumer time, then reports QUICK STOP ACTIVE in TPDO1
    t_hb = times(frames, CTL_HB)[-1]
    assert t_hb <= run.t_kill + 0.05
    _check_common_rates([f for f in frames if f.t <= t_hb], run.k)
    for n in NODES:
        emcy = [
            f
            for f in frames
            if f.can_id == co.EMCY_BASE + n and f.t > t_hb and f.data[:2] == b"\x30\x81"
        ]
        assert emcy, f"node {n}: no EMCY 0x8130"
        dt = emcy[0].t - t_hb
        assert CONSUMER_TIMEOUT_S * run.k * 0.9 <= dt <= (CONSUMER_TIMEOUT_S + 0.1) * run.k + 0.3
        sw = [
            struct.unpack("<H", f.data[:2])[0]
            for f in frames
            if f.can_id == co.tpdo_cob_id(1, n) and f.t > emcy[0].t
        ]
        # QUICK STOP ACTIVE (xx17), or already SWITCH ON DISABLED (x040) once the motors stand
        assert sw and all(w & 0x6F == 0x07 or w & 0x4F == 0x40 for w in sw), [hex(w) for w in sw]
        vel = [
            _targets(f)
            for f in frames
            if f.can_id == co.tpdo_cob_id(2, n) and f.t > emcy[0].t + 0.5 * run.k
        ]
        assert vel and all(abs(a) < 10 and abs(b) < 10 for a, b in vel)  # < 1 rpm (0.1 rpm)
        assert times(frames, co.HEARTBEAT_BASE + n)[-1] > emcy[0].t  # the drive lives on
        assert not [f for f in frames if f.can_id == co.rpdo_cob_id(2, n) and f.t > run.t_dead]

"""Lockstep system tests: the whole controller through its real drivers against sim_hw.

Every byte crosses a real OS interface: VLP-16 packets over loopback UDP, NMEA and WitMotion
frames through ptys, CANopen frames on a python-can virtual bus.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mower_base.scenario import PAPER_SCENARIOS, Datum, paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public
from sim_hw.orchard import Fault

pytestmark = pytest.mark.timeout(300)
CFG = load_config(DEFAULT_CONFIG)
CRUISE = CFG.control.cruise_mps


# the supervisor without the lane hold of issue 20 (no row fit is ever good enough)
NO_LANE_HOLD = dataclasses.replace(
    CFG, safety=dataclasses.replace(CFG.safety, lane_hold_lateral_sigma_m=1e-6)
)


def run(name="paper_field_1", faults=(), duration_s=None, scenario=None, cfg=CFG):
    sc = scenario or load_scenario(paper_scenario_path(name))
    r = SimRun(sc, cfg, faults=tuple(Fault.parse(f) for f in faults), duration_s=duration_s)
    summary = r.run()
    return r, summary


def speed_at(r, t):
    return min(r.trace, key=lambda row: abs(row[0] - t))[3]


def assert_blade_off_when_stopped(r):
    """Never commanded outside RUNNING, and the real blade motor (the emulated drive on the
    bus) spins down: below 5 % of its speed within 2 s of leaving RUNNING."""
    bad = [(t, st) for t, st, blade, _, _ in r.trace if blade and st != "RUNNING"]
    assert not bad, bad[:3]
    rpm = CFG.drives.blade.rpm
    assert max(row[4] for row in r.trace) > 0.9 * rpm  # it did mow
    left = None
    for t, st, _, _, blade_rpm in r.trace:
        if st != "RUNNING":
            left = t if left is None else left
            if t - left > 2.0:
                assert abs(blade_rpm) < 0.05 * rpm, (t, st, blade_rpm)
        else:
            left = None


@functools.cache
def paper_run(name):
    """One run of each paper scenario for the tests that ask for it, kept for this worker's
    session: tests that share one carry the same ``xdist_group`` (make test: loadgroup)."""
    return run(name)


SHARED = {"paper_field_2": pytest.mark.xdist_group("paper_field_2")}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=SHARED.get(n, ())) for n in PAPER_SCENARIOS]
)
def test_paper_scenarios(name):
    r, s = paper_run(name)
    assert s["success"], public(s)
    assert s["collisions"] == [] and s["row_crossings"] == 0
    assert s["final_state"] == "STOPPED"
    assert [st["reason"] for st in s["stops"]] == ["mission_complete"]
    assert s["min_clearance_m"] > 0.1
    assert s["odo_scale"] == pytest.approx(1.0, abs=0.005)  # the rig's wheels are as believed
    if "field" in name:  # the paper's field test: 0.137 m and 2.3-2.7 % longer
        assert s["max_deviation_m"] <= 0.15
        assert abs(s["path_length_m"] - s["reference_length_m"]) <= 0.03 * s["reference_length_m"]
    # the drives were left disabled and the bus quiet
    for node in s["drive_states"].values():
        assert node["cia402"] != "OPERATION_ENABLED" and node["nmt"] == "STOPPED"
    assert_blade_off_when_stopped(r)


@SHARED["paper_field_2"]
def test_rotated_orchard_elsewhere_gives_the_same_result():
    base = load_scenario(paper_scenario_path("paper_field_2"))
    world = dataclasses.replace(
        base.world,
        datum=Datum(lat_deg=-33.92, lon_deg=18.42, alt_m=40.0),
        row_bearing_deg=30.0,
        row_origin_enu_m=(12.0, -7.5),
    )
    rotated = dataclasses.replace(base, world=world)
    _, a = paper_run("paper_field_2")  # the unrotated one: test_paper_scenarios' run
    _, b = run(scenario=rotated)
    assert a["success"] and b["success"]
    assert b["path_length_m"] == pytest.approx(a["path_length_m"], abs=0.1)
    assert b["max_deviation_m"] <= 0.15
    assert math.dist(a["final_sd_m"], b["final_sd_m"]) < 0.1


def test_lidar_silence_stops_within_timeout():
    r, s = run(faults=["lidar-silence@10"], duration_s=14)
    stop = s["stops"][0]
    assert "lidar_stale" in stop["reason"]
    assert 10.0 < stop["t_s"] <= 10.0 + CFG.safety.lidar_timeout_s + 0.2
    assert speed_at(r, 13.5) == pytest.approx(0.0, abs=0.01)
    assert s["collisions"] == []
    assert_blade_off_when_stopped(r)


def test_gnss_loss_slows_then_stops():
    """Without any fix the robot slows, a held lane or not (the row fit says nothing along the
    row), and stops after gnss_no_fix_stop_s."""
    r, s = run(faults=["gnss-loss@10"], duration_s=16)
    assert speed_at(r, 9.5) == pytest.approx(CRUISE, abs=0.05)
    assert speed_at(r, 12.0) <= CFG.safety.degraded_speed_scale * CRUISE + 0.03  # slowed
    assert speed_at(r, 12.0) > 0.1
    stop = s["stops"][0]
    assert "gnss_lost" in stop["reason"]
    assert 10.0 + CFG.safety.gnss_no_fix_stop_s - 0.2 < stop["t_s"] < 10.0 + 3.5
    assert speed_at(r, 15.5) == pytest.approx(0.0, abs=0.01)
    assert_blade_off_when_stopped(r)


def test_rtk_float_slows_and_the_blade_stops_unless_the_rows_hold_the_lane():
    def blade_at(r, t):
        return min(r.trace, key=lambda row: abs(row[0] - t))[2]

    r, s = run(faults=["rtk-float@8+6"], cfg=NO_LANE_HOLD)
    assert s["success"], public(s)
    assert blade_at(r, 7.0) and not blade_at(r, 11.0) and blade_at(r, 16.0)
    assert speed_at(r, 11.0) <= CFG.safety.degraded_speed_scale * CRUISE + 0.03
    # the trunk rows hold the lane (issue 20): float changes nothing in it
    r, s = run(faults=["rtk-float@8+6"])
    assert s["success"], public(s)
    assert all(blade_at(r, t) for t in (7.0, 9.0, 11.0, 13.0, 16.0))
    assert speed_at(r, 11.0) == pytest.approx(CRUISE, abs=0.05)


def test_imu_silence_stops():
    r, s = run(faults=["imu-silence@6"], duration_s=9)
    stop = s["stops"][0]
    assert "imu_stale" in stop["reason"] and stop["t_s"] <= 6.0 + CFG.safety.imu_timeout_s + 0.2
    assert speed_at(r, 8.5) == pytest.approx(0.0, abs=0.01)


@pytest.mark.parametrize("kind", ["drive-heartbeat", "drive-fault"])
def test_drive_faults_latch_and_stop(kind):
    r, s = run(faults=[f"{kind}@8"], duration_s=14)
    assert s["final_state"] == "FAULT"
    fault = s["drive_faults"][0]
    timeout = CFG.drives.drive_heartbeat_timeout_ms / 1000.0
    assert 8.0 <= fault["t_s"] <= 8.0 + (timeout + 0.2 if kind == "drive-heartbeat" else 0.2)
    assert ("heartbeat" in fault["reason"]) == (kind == "drive-heartbeat")
    assert speed_at(r, s["sim_time_s"]) == pytest.approx(0.0, abs=0.01)
    assert s["collisions"] == []
    assert_blade_off_when_stopped(r)


def test_a_controller_stall_past_the_drives_consumer_time_is_a_fault_not_running():
    # The loop hangs for 0.4 s (a start-up stall under emulation did this in the HIL suite):
    # the drives' consumer time (3 x 100 ms) runs out and they quick-stop by themselves; their
    # heartbeats wait in the socket, so the controller sees no heartbeat loss when it wakes.
    # It must see that the drives stopped running, not go on RUNNING with a robot that stands.
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, CFG, duration_s=14)
    tick = r.ctl.loop.tick
    r.ctl.loop.tick = lambda now: None if 8.0 <= now < 8.4 else tick(now)
    s = r.run()
    assert CFG.drives.consumer_timeout_ms < 400
    assert s["final_state"] == "FAULT"
    fault = s["drive_faults"][0]
    assert 8.4 <= fault["t_s"] <= 8.4 + 0.2, fault
    assert "switch_on_disabled" in fault["reason"] and "heartbeat error" in fault["reason"]
    assert speed_at(r, s["sim_time_s"]) == pytest.approx(0.0, abs=0.01)
    assert_blade_off_when_stopped(r)


def test_person_stepping_in_stops_then_the_row_completes():
    r, s = run(faults=["person@10"])
    assert s["success"], public(s)
    assert s["collisions"] == []
    stop = s["stops"][0]
    assert stop["reason"] in ("intrusion", "obstacle_stop_zone", "intrusion,obstacle_stop_zone")
    assert 10.0 <= stop["t_s"] <= 10.6
    assert speed_at(r, 15.0) == pytest.approx(0.0, abs=0.01)  # waits while the person stands
    assert speed_at(r, 24.0) > 0.2  # the person left at 20 s: it goes on
    assert_blade_off_when_stopped(r)


def test_bad_scenario_is_rejected_before_any_device_opens(tmp_path, capsys):
    from mower_ctl.cli import main

    bad = tmp_path / "s.yaml"
    bad.write_text("name: x\nrow: {width_m: -1}\n")
    t0 = time.monotonic()
    assert main(["--sim", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: row.width_m: must be >= 1.5" in err
    assert time.monotonic() - t0 < 2.0
    cfg = tmp_path / "c.yaml"
    cfg.write_text("drives: {track_width_m: 0}\n")
    assert main(["--sim", "--config", str(cfg)]) == 2
    assert "drives.track_width_m" in capsys.readouterr().err
    assert main(["--sim", "--fault", "meteor@3"]) == 2


def test_sigterm_in_realtime_mode_disables_the_drives_and_exits_0(tmp_path):
    summary = tmp_path / "s.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mower_ctl.cli",
            "--sim",
            "--realtime",
            "--duration",
            "60",
            "--summary-json",
            str(summary),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        deadline = time.monotonic() + 60
        for line in p.stdout:  # wait until it mows
            if "RUNNING" in line and "v 0.4" in line or time.monotonic() > deadline:
                break
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    s = json.loads(summary.read_text())
    assert s["final_state"] == "STOPPED"
    assert s["stops"][-1]["reason"] == "sigterm"
    for node in s["drive_states"].values():
        assert node["cia402"] != "OPERATION_ENABLED" and node["nmt"] == "STOPPED"
    assert s["collisions"] == []


def state_at(r, t):
    return min(r.trace, key=lambda row: abs(row[0] - t))[1]


def test_a_latched_fault_clears_only_on_an_explicit_reset():
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, CFG, faults=(Fault.parse("drive-fault@8"),), resets_s=(12.0,))
    s = r.run()
    assert state_at(r, 11.9) == "FAULT"  # latched until the operator resets it
    assert state_at(r, 12.5) == "RUNNING"
    assert s["success"], public(s)
    assert len(s["drive_faults"]) == 1
    # a reset does not clear what is still faulty: a drive that stopped answering
    r = SimRun(sc, CFG, faults=(Fault.parse("drive-heartbeat@8"),), resets_s=(10.0,), duration_s=15)
    s = r.run()
    assert s["final_state"] == "FAULT" and state_at(r, 12.5) == "FAULT"

"""The command line of a run (issue 14): what reaches the simulation, and the exit codes.

Lockstep runs through the real drivers, as in test_sim_controller.py, and real processes for
what only a process shows (exit codes, a closed pipe, a kernel without SocketCAN).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, exit_code, public
from sim_hw.orchard import Fault

pytestmark = pytest.mark.timeout(300)
CFG = load_config(DEFAULT_CONFIG)
ROOT = Path(__file__).resolve().parents[2]


def lockstep(faults, resets_s=(), duration_s=None):
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(
        sc,
        CFG,
        faults=tuple(Fault.parse(f) for f in faults),
        resets_s=resets_s,
        duration_s=duration_s,
    )
    return r, r.run()


def state_at(r, t):
    return min(r.trace, key=lambda row: abs(row[0] - t))[1]


def events(r, node_id=1):
    return [(e.t_s, e.what) for e in r.orchard.drives.emulator(node_id).events]


# ------------------------------------------------------------------ +D of the drive faults


def speed_at(r, t):
    return min(r.trace, key=lambda row: abs(row[0] - t))[3]


def test_drive_heartbeat_with_a_duration_reconnects_and_a_reset_then_resumes():
    r, s = lockstep(["drive-heartbeat@4+2"], resets_s=(8.0,), duration_s=11)
    ev = events(r)
    off = [t for t, what in ev if what == "disconnected"]
    on = [t for t, what in ev if what == "reconnected"]
    assert off == [pytest.approx(4.0, abs=0.03)] and on == [pytest.approx(6.0, abs=0.03)]
    assert state_at(r, 5.5) == "FAULT"
    assert state_at(r, 7.9) == "FAULT"  # back on the bus, but latched until the reset
    assert state_at(r, 8.5) == "RUNNING" and speed_at(r, 10.9) > 0.2  # mows on
    assert len(s["drive_faults"]) == 1 and "heartbeat" in s["drive_faults"][0]["reason"]
    assert s["collisions"] == [] and s["row_crossings"] == 0


def test_drive_heartbeat_with_a_duration_stays_latched_without_a_reset():
    # a reset due after the end keeps the run going past the reconnection (a latched fault
    # with no reset to come ends a run once the robot stands)
    r, s = lockstep(["drive-heartbeat@4+2"], resets_s=(30.0,), duration_s=9)
    assert "reconnected" in {what for _, what in events(r)}
    assert state_at(r, 8.9) == "FAULT" and speed_at(r, 8.9) == pytest.approx(0.0, abs=0.01)
    assert s["final_state"] == "FAULT" and not s["success"]
    assert exit_code(s) == 1


def test_drive_fault_with_a_duration_refuses_a_reset_until_its_cause_is_gone():
    r, s = lockstep(["drive-fault@4+4"], resets_s=(6.0, 10.0))
    ev = events(r)
    refused = [t for t, what in ev if what == "fault_reset_refused"]
    done = [t for t, what in ev if what == "fault_reset"]
    assert refused and all(6.0 <= t < 8.0 for t in refused)
    assert done and min(done) >= 10.0
    assert state_at(r, 7.0) == "FAULT" and state_at(r, 9.9) == "FAULT"
    assert state_at(r, 10.5) == "RUNNING"
    assert s["success"], public(s)
    assert len(s["drive_faults"]) == 1  # one latch, held through the refused reset
    assert exit_code(s) == 0  # a fault that an operator's reset cleared: the run succeeded


# ------------------------------------------------------------------ --reset-at and exit codes


def test_reset_at_reaches_the_simulation(tmp_path):
    from mower_ctl.cli import main

    out = tmp_path / "s.json"
    argv = ["--fault", "drive-fault@3", "--reset-at", "4", "--duration", "8"]
    assert main(["--sim", *argv, "--summary-json", str(out)]) == 1  # 8 s: short of the goal
    s = json.loads(out.read_text())
    assert s["final_state"] == "RUNNING" and s["reason"] == "goal_not_reached"  # reset, went on
    assert len(s["drive_faults"]) == 1 and 3.0 <= s["drive_faults"][0]["t_s"] <= 3.2
    assert s["sim_time_s"] == pytest.approx(8.0, abs=0.05)


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["--duration", "5"], "goal_not_reached"),  # the duration ran out short of the goal
        (["--fault", "drive-fault@6"], "fault: "),  # latched, never reset
    ],
)
def test_a_failed_sim_run_exits_1(tmp_path, argv, reason):
    from mower_ctl.cli import main

    out = tmp_path / "s.json"
    assert main(["--sim", *argv, "--summary-json", str(out)]) == 1
    s = json.loads(out.read_text())
    assert not s["success"] and s["reason"].startswith(reason), s["reason"]


def _popen(*args, cwd=ROOT):
    """Unbuffered: each line reaches the pipe when printed, as a slow writer's would."""
    return subprocess.Popen(
        [sys.executable, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=cwd,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


@pytest.mark.parametrize(
    "argv",
    [
        ["-m", "mower_ctl.cli", "plan", "--paper", "--json"],  # 137 kB: more than a pipe holds
        ["-m", "mower_ctl.cli", "plan", "--paper"],  # a table per scenario as it is planned
        ["-m", "mower_ctl.cli", "--sim", "--duration", "30"],  # status lines while it runs
    ],
    ids=["plan-json", "plan-table", "sim-status"],
)
def test_a_reader_that_closes_the_pipe_early_ends_it_quietly_with_141(argv):
    p = _popen(*argv)
    try:
        first = p.stdout.read(100)  # `| head -c 100`: then the reader is gone
        p.stdout.close()
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert len(first) == 100
    assert p.returncode == 128 + signal.SIGPIPE, err.decode()
    assert b"Traceback" not in err and b"BrokenPipeError" not in err, err.decode()


def test_mower_sim_without_socketcan_explains_and_exits_1(tmp_path):
    # No SocketCAN on this machine (AF_CAN fails with errno 97); with SocketCAN, there is no
    # interface of this name (errno 19). Either way: what is missing, how to get it, exit 1.
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim_hw.cli",
            "--can-channel",
            "vcannotthere9",
            "--device-file",
            str(tmp_path / "devices.json"),
            "--lidar-port",
            "9",
            "--duration",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert p.returncode == 1, p.stderr
    assert "SocketCAN" in p.stderr and "ip link add dev vcannotthere9 type vcan" in p.stderr
    assert "Traceback" not in p.stderr

"""`mower-ctl --config FILE` on the vehicle: clear errors, never a traceback."""

import argparse
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
import yaml

from mower_ctl.config import CONFIG_DIR, load_config, load_scenario
from mower_ctl.sim import on_bus
from mower_ctl.vehicle import RUN_MARKER, begin_run, end_run, run_vehicle
from sim_hw.orchard import Fault, SimOrchard
from sim_hw.rig import Rig


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "mower_ctl.cli", *args], capture_output=True, text=True, timeout=60
    )


# what a vehicle's file must give (mower_ctl/config/vehicle.py): config/hil.yaml's site and pass
SITE_AND_MISSION = """\
site:
  datum: {lat_deg: 36.2, lon_deg: 117.1, alt_m: 150.0}
  row_origin_enu_m: [0.0, 0.0]
  row_bearing_deg: 0.0
  row_length_m: 25.0
mission:
  passes: [{start: [0.0, 0.0], end: [20.0, 0.0]}]
  row_width_m: 4.0
"""


@pytest.mark.parametrize(
    "section",
    [
        "ntrip: {url: 'ntrip://me@127.0.0.1:2101/MOUNT', password_file: %s}\n",
        "operator: {broker_url: 'mqtt://mower1@127.0.0.1:1883', password_file: %s}\n",
    ],
)
def test_a_password_file_it_cannot_read_is_a_configuration_error(tmp_path, section):
    missing = tmp_path / "no-such-password"
    cfg = tmp_path / "mower.yaml"
    cfg.write_text(SITE_AND_MISSION + section % missing)
    p = run("--config", str(cfg))
    assert p.returncode == 2, p.stderr
    assert "a password file cannot be read" in p.stderr and str(missing) in p.stderr
    assert "Traceback" not in p.stderr


def test_unknown_device_path_is_a_clear_error_at_start(tmp_path):
    cfg = tmp_path / "mower.yaml"
    cfg.write_text(
        "gnss: {port: /dev/does-not-exist-gnss}\n"
        "lidar: {bind_address: 127.0.0.1, bind_port: 0, source_address: 127.0.0.1}\n"
        "drives:\n  can: {interface: virtual, channel: vehicle-entry-test}\n" + SITE_AND_MISSION
    )
    p = run("--config", str(cfg))
    assert p.returncode == 1
    assert "/dev/does-not-exist-gnss" in p.stderr and "does not exist" in p.stderr
    assert "Traceback" not in p.stderr


def test_missing_or_malformed_configuration(tmp_path):
    p = run("--config", str(tmp_path / "absent.yaml"))
    assert p.returncode == 2 and "cannot read" in p.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("safety: {lidar_timeout_s: -1}\n")
    p = run("--config", str(bad))
    assert p.returncode == 2
    assert f"{bad}: safety.lidar_timeout_s: must be > 0 and <= 10 (got -1)" in p.stderr
    assert "Traceback" not in p.stderr


def test_when_a_vehicle_run_ends():
    from mower_ctl.safety import State
    from mower_ctl.vehicle import run_is_over

    # SIGTERM in FAULT ends at once (a controlled stop never comes from FAULT)
    assert run_is_over(State.FAULT, stop_asked=True)
    assert not run_is_over(State.FAULT, stop_asked=False)  # waits for the operator's reset
    assert run_is_over(State.STOPPED, stop_asked=True)
    for st in (State.RUNNING, State.PAUSED, State.STOPPING, State.IDLE, State.INIT):
        assert not run_is_over(st, stop_asked=True) and not run_is_over(st, stop_asked=False)


# ------------------------------------------------------------------ exit codes of a vehicle run


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _vehicle_run(tmp_path, faults, sigterm_at_s, autostart=True, recording=None):
    """``run_vehicle`` (the service's main, unchanged) on its real-time clock against the
    simulated orchard stepped on the wall clock in a thread of this process: the drives on a
    python-can virtual bus, GNSS and IMU on ptys, the LiDAR to 127.0.0.1 (config/hil.yaml
    with those endpoints). SIGTERM to this process at ``sigterm_at_s``; ``recording``: the
    file's recording section. Returns (exit code, orchard)."""
    raw = yaml.safe_load((CONFIG_DIR / "hil.yaml").read_text())
    devices = tmp_path / "devices.json"
    port = _free_udp_port()
    raw["drives"]["can"] = {"interface": "virtual", "channel": f"vehicle-exit-{tmp_path.name}"}
    raw["lidar"]["bind_port"] = port
    raw["gnss"]["port_file"] = raw["imu"]["port_file"] = str(devices)
    raw["mission"]["state_dir"] = str(tmp_path / "state")
    if recording is not None:
        raw["recording"] = recording
    if not autostart:
        del raw["mission"]["autostart"]  # the vehicle's default: wait IDLE for a start
    path = tmp_path / "vehicle.yaml"
    path.write_text(yaml.safe_dump(raw))
    cfg = load_config(path)
    orchard = SimOrchard(
        load_scenario(CONFIG_DIR / "scenarios" / "paper_field_1.yaml"),
        on_bus(Rig(), cfg),  # the nominal robot, wired as config/hil.yaml expects
        lidar_target=("127.0.0.1", port),
        device_file=devices,
        faults=tuple(Fault.parse(f) for f in faults),
    )
    done = threading.Event()

    def world() -> None:  # the orchard in real time, as mower-sim paces it
        dt, t, t0 = 0.01, 0.0, time.monotonic()
        signalled = False
        while not done.is_set():
            orchard.step(t, t + dt)
            t += dt
            if t >= sigterm_at_s and not signalled:
                signalled = True
                os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(max(0.0, t0 + t - time.monotonic()))

    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)}
    thread = threading.Thread(target=world, daemon=True)
    thread.start()
    try:
        rc = run_vehicle(argparse.Namespace(config=str(path), broker=None, robot_id=None))
    finally:
        done.set()
        thread.join(10)
        orchard.close()
        for s, h in handlers.items():
            signal.signal(s, h)
    return rc, orchard


@pytest.mark.timeout(120)
def test_a_vehicle_run_stopped_by_sigterm_exits_0(tmp_path):
    rc, orchard = _vehicle_run(tmp_path, faults=(), sigterm_at_s=5.0)
    assert orchard.truth.path_length_m > 0.3  # it mowed before the stop
    assert abs(orchard.vehicle.speed_mps) < 0.01
    assert rc == 0


@pytest.mark.timeout(120)
def test_a_vehicle_run_that_ends_in_fault_exits_1(tmp_path):
    rc, orchard = _vehicle_run(tmp_path, faults=("drive-fault@4",), sigterm_at_s=6.0)
    assert orchard.truth.path_length_m > 0.3
    assert orchard.drives.emulator(1).first_event("fault") is not None
    assert abs(orchard.vehicle.speed_mps) < 0.01
    assert rc == 1


@pytest.mark.timeout(120)
def test_the_vehicle_comes_up_idle_and_never_moves_without_a_start(tmp_path, caplog):
    caplog.set_level(logging.INFO)
    rc, orchard = _vehicle_run(tmp_path, faults=(), sigterm_at_s=8.0, autostart=False)
    assert rc == 0
    assert orchard.truth.path_length_m < 0.01 and abs(orchard.vehicle.speed_mps) < 1e-3
    assert orchard.drives.blade_rpm() == 0.0
    states = [r.getMessage().split()[2] for r in caplog.records if r.getMessage().startswith("t ")]
    assert states and set(states) <= {"INIT", "IDLE"}, states
    assert "IDLE" in states  # it came up (drives enabled, every sensor live), and waited
    assert not (tmp_path / "state" / RUN_MARKER).exists()  # a clean end


@pytest.mark.timeout(120)
def test_after_an_unclean_end_the_autostart_waits_idle(tmp_path, caplog):
    # what a SIGKILL, a crash or a watchdog abort leaves behind: the marker of a run under way
    (tmp_path / "state").mkdir()
    (tmp_path / "state" / RUN_MARKER).write_text("pid 4242 started 1800000000\n")
    caplog.set_level(logging.INFO)
    rc, orchard = _vehicle_run(tmp_path, faults=(), sigterm_at_s=8.0)
    assert orchard.truth.path_length_m < 0.01  # configured to autostart, and it did not
    assert any(
        "autostart skipped: the last run did not end cleanly" in r.getMessage()
        and "pid 4242" in r.getMessage()
        for r in caplog.records
    )
    assert rc == 0 and not (tmp_path / "state" / RUN_MARKER).exists()


def test_the_run_marker_says_whether_the_last_run_ended_cleanly(tmp_path):
    state = tmp_path / "state"
    assert begin_run(state) is None  # first run: nothing left over
    assert (state / RUN_MARKER).exists()  # under way (a SIGKILL now would leave it)
    why = begin_run(state)
    assert why is not None and why.startswith("the last run did not end cleanly")
    end_run(state)
    assert begin_run(state) is None
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.geteuid() != 0:  # root writes anyway
            assert begin_run(ro).startswith(f"cannot note the run in {ro}")
    finally:
        ro.chmod(0o700)


def test_a_socketcan_channel_that_cannot_open_says_what_is_missing(tmp_path):
    # This machine has no SocketCAN (AF_CAN: errno 97); one with SocketCAN has no interface
    # of this name (errno 19): either way the message names SocketCAN and how to get it.
    raw = yaml.safe_load((CONFIG_DIR / "hil.yaml").read_text())
    raw["drives"]["can"]["channel"] = "vcannotthere9"
    raw["lidar"]["bind_port"] = 0
    cfg = tmp_path / "hil.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    p = run("--config", str(cfg))
    assert p.returncode == 1, p.stderr
    assert "SocketCAN" in p.stderr and "ip link add dev vcannotthere9 type vcan" in p.stderr
    assert "Traceback" not in p.stderr

"""`mower-ctl --config FILE` on the vehicle: clear errors, never a traceback."""

import subprocess
import sys


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "mower_ctl.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_unknown_device_path_is_a_clear_error_at_start(tmp_path):
    cfg = tmp_path / "mower.yaml"
    cfg.write_text(
        "gnss: {port: /dev/does-not-exist-gnss}\n"
        "lidar: {bind_address: 127.0.0.1, bind_port: 0, source_address: 127.0.0.1}\n"
        "drives:\n  can: {interface: virtual, channel: vehicle-entry-test}\n"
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
    for st in (State.RUNNING, State.PAUSED, State.STOPPING, State.READY, State.INIT):
        assert not run_is_over(st, stop_asked=True) and not run_is_over(st, stop_asked=False)

"""sd_notify from a real simulated run: READY, WATCHDOG at its rate, none while stalled,
STOPPING at the end, all received on a real AF_UNIX datagram socket."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(120)


def test_notifications_of_a_realtime_run():
    name = f"mower-ctl-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(0.2)
    env = dict(os.environ, NOTIFY_SOCKET="@" + name, WATCHDOG_USEC="1000000", PYTHONUNBUFFERED="1")
    env.pop("WATCHDOG_PID", None)
    p = subprocess.Popen(
        [sys.executable, "-m", "mower_ctl.cli", "--sim", "--realtime", "--duration", "60"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    got: list[tuple[float, str]] = []

    def collect(until_s: float) -> None:
        while time.monotonic() < until_s:
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue
            t = time.monotonic()
            got.extend((t, line) for line in data.decode().splitlines())

    try:
        deadline = time.monotonic() + 40
        while not any(m == "READY=1" for _, m in got) and time.monotonic() < deadline:
            collect(time.monotonic() + 0.2)
        t_ready = next(t for t, m in got if m == "READY=1")
        collect(time.monotonic() + 3.0)
        p.send_signal(signal.SIGSTOP)  # the loop stalls
        t_stop = time.monotonic()
        collect(t_stop + 2.0)
        p.send_signal(signal.SIGCONT)
        t_cont = time.monotonic()
        collect(t_cont + 2.0)
        p.send_signal(signal.SIGTERM)
        collect(time.monotonic() + 8.0)
        assert p.wait(timeout=20) == 0
    finally:
        if p.poll() is None:
            p.kill()
        sock.close()
    msgs = [m for _, m in got]
    assert msgs.count("READY=1") == 1
    dogs = [t for t, m in got if m == "WATCHDOG=1"]
    healthy = [t for t in dogs if t_ready <= t <= t_stop]
    gaps = [b - a for a, b in zip(healthy, healthy[1:], strict=False)]
    # fed every WatchdogSec/2 (0.5 s); systemd needs one within every WatchdogSec (1 s)
    assert len(healthy) >= 5 and sorted(gaps)[len(gaps) // 2] <= 0.55 and max(gaps) < 0.9
    assert not [t for t in dogs if t_stop + 0.1 < t < t_cont]  # none while stalled
    assert [t for t in dogs if t > t_cont + 0.1]  # feeding again once it runs
    assert any(m.startswith("STATUS=RUNNING") for m in msgs)
    assert any(m == "STOPPING=1" for m in msgs)
    assert msgs.index("STOPPING=1") > msgs.index("READY=1")

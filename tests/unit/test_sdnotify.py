"""sd_notify against a real AF_UNIX datagram socket that the test binds (path and @abstract)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from mower_ctl.sdnotify import ReadinessGate, SdNotifier, ServiceLink, WatchdogPolicy

TICK_S = 0.02  # the 50 Hz loop
WATCHDOG_USEC = 2_000_000  # WatchdogSec=2s of systemd/mower-ctl.service


class Receiver:
    """The service manager's end: a bound AF_UNIX datagram socket."""

    def __init__(self, sock: socket.socket, env_name: str):
        self.sock = sock
        self.env_name = env_name

    def drain(self) -> list[str]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(4096).decode())
            except BlockingIOError:
                return out


@pytest.fixture(params=["path", "abstract"])
def receiver(request, tmp_path: Path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if request.param == "path":
        path = tmp_path / "notify.sock"
        sock.bind(str(path))
        name = str(path)
    else:
        abstract = f"mower-ctl-test-{uuid.uuid4().hex}"
        sock.bind(b"\0" + abstract.encode())
        name = "@" + abstract
    sock.setblocking(False)
    yield Receiver(sock, name)
    sock.close()


def test_no_notify_socket_is_a_silent_noop():
    n = SdNotifier.from_env({})
    assert not n.enabled and not n.watchdog_enabled
    assert n.watchdog_interval_s() is None
    assert not n.ready() and not n.status("x") and not n.watchdog() and not n.stopping()
    assert n.sent == 0 and n.send_errors == 0
    link = ServiceLink(n)
    assert link.watchdog is None
    link.tick(0.0, healthy=True, drives_enabled=False, sensors_fresh=True, status="INIT")
    assert not link.ready
    link.tick(0.1, healthy=True, drives_enabled=True, sensors_fresh=True, status="RUNNING")
    assert link.ready and n.sent == 0 and n.send_errors == 0
    link.stopping()


def test_env_parsing_watchdog_pid_and_bad_values():
    env = {"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "2000000"}
    n = SdNotifier.from_env(env)
    assert n.address == "/run/x" and n.watchdog_interval_s() == pytest.approx(1.0)
    assert n.watchdog_interval_s(0.25) == pytest.approx(0.5)
    assert n.watchdog_interval_s(0.9) == pytest.approx(1.0)  # never less often than twice
    assert SdNotifier.from_env({**env, "WATCHDOG_PID": str(os.getpid())}).watchdog_enabled
    assert not SdNotifier.from_env({**env, "WATCHDOG_PID": str(os.getpid() + 1)}).watchdog_enabled
    assert SdNotifier.from_env({**env, "WATCHDOG_PID": "7"}, pid=7).watchdog_enabled
    assert not SdNotifier.from_env({**env, "WATCHDOG_USEC": "soon"}).watchdog_enabled
    assert not SdNotifier.from_env({**env, "WATCHDOG_USEC": "0"}).watchdog_enabled
    assert SdNotifier.from_env({"NOTIFY_SOCKET": "@abc"}).address == b"\0abc"
    assert not SdNotifier.from_env({"NOTIFY_SOCKET": "relative/path"}).enabled


def test_send_error_is_counted_not_raised(tmp_path: Path):
    n = SdNotifier(str(tmp_path / "nobody-listens"), WATCHDOG_USEC)
    assert n.enabled
    assert n.watchdog() is False and n.status("x") is False
    assert n.send_errors == 2 and n.sent == 0 and n.last_error
    link = ServiceLink(n)
    for i in range(100):
        link.tick(
            i * TICK_S, healthy=True, drives_enabled=True, sensors_fresh=True, status=f"RUNNING {i}"
        )
    assert n.sent == 0 and n.send_errors < 20  # status retries are rate limited too


def test_fields_reach_the_socket(receiver: Receiver):
    n = SdNotifier.from_env({"NOTIFY_SOCKET": receiver.env_name})
    assert n.ready("RUNNING")
    assert n.status("PAUSED: obstacle\nin stop zone")
    assert n.watchdog()
    assert n.stopping()
    assert receiver.drain() == [
        "READY=1\nSTATUS=RUNNING",
        "STATUS=PAUSED: obstacle in stop zone",
        "WATCHDOG=1",
        "STOPPING=1",
    ]
    assert n.sent == 4 and n.send_errors == 0
    n.close()


def test_watchdog_policy_rate_and_health():
    p = WatchdogPolicy(1.0)
    feeds = [i * TICK_S for i in range(500) if p.tick(i * TICK_S, healthy=True)]
    gaps = [b - a for a, b in zip(feeds, feeds[1:], strict=False)]
    assert feeds[0] == 0.0 and len(feeds) == 10
    assert all(1.0 <= g <= 1.0 + TICK_S + 1e-9 for g in gaps)
    p2 = WatchdogPolicy(1.0)
    assert not any(p2.tick(i * TICK_S, healthy=False) for i in range(500))
    assert p2.feeds == 0 and p2.unhealthy_ticks == 500
    with pytest.raises(ValueError):
        WatchdogPolicy(0.0)


def test_readiness_gate_once():
    g = ReadinessGate()
    assert not g.update(drives_enabled=False, sensors_fresh=True)
    assert not g.update(drives_enabled=True, sensors_fresh=False)
    assert g.update(drives_enabled=True, sensors_fresh=True)
    assert not g.update(drives_enabled=True, sensors_fresh=True)
    assert not g.update(drives_enabled=False, sensors_fresh=False) and g.ready


def test_simulated_run(receiver: Receiver):
    """Startup, a healthy run, a stall, an unhealthy spell, recovery, controlled stop."""
    link = ServiceLink.from_env(
        {
            "NOTIFY_SOCKET": receiver.env_name,
            "WATCHDOG_USEC": str(WATCHDOG_USEC),
            "WATCHDOG_PID": str(os.getpid()),
        }
    )
    timeout_s = WATCHDOG_USEC * 1e-6
    log: list[tuple[float, str]] = []
    t = 0.0

    def run(duration_s: float, **kw) -> None:
        nonlocal t
        end = t + duration_s
        while t < end - 1e-9:
            link.tick(t, **kw)
            log.extend((t, m) for m in receiver.drain())
            t = round(t + TICK_S, 9)

    run(1.0, healthy=True, drives_enabled=False, sensors_fresh=False, status="INIT")
    run(0.5, healthy=True, drives_enabled=True, sensors_fresh=False, status="INIT")
    t_ready = t
    run(5.0, healthy=True, drives_enabled=True, sensors_fresh=True, status="RUNNING")
    t_stall = t
    t = round(t + 3.0, 9)  # the loop hangs: tick() is not called at all
    t_unhealthy = t
    run(2.0, healthy=False, drives_enabled=True, sensors_fresh=True, status="FAULT")
    t_recovered = t
    run(2.0, healthy=True, drives_enabled=True, sensors_fresh=True, status="READY")
    link.stopping("STOPPING: drives disabled")
    log.extend((t, m) for m in receiver.drain())

    ready = [(ts, m) for ts, m in log if "READY=1" in m.split("\n")]
    assert ready == [(t_ready, "READY=1\nSTATUS=RUNNING")]
    statuses = [m for _, m in log if m.startswith("STATUS=")]
    assert statuses == ["STATUS=INIT", "STATUS=FAULT", "STATUS=READY"]
    assert log[-1][1] == "STOPPING=1\nSTATUS=STOPPING: drives disabled"

    feeds = [ts for ts, m in log if m == "WATCHDOG=1"]
    healthy_spans = [(0.0, t_stall), (t_recovered, t)]
    assert all(any(a <= f < b for a, b in healthy_spans) for f in feeds)
    assert not [f for f in feeds if t_stall <= f < t_recovered]  # stalled or unhealthy: silent
    for a, b in healthy_spans:
        inside = [f for f in feeds if a <= f < b]
        gaps = [y - x for x, y in zip(inside, inside[1:], strict=False)]
        assert inside and inside[0] == a
        assert max(gaps) <= timeout_s / 2 + TICK_S + 1e-9  # at least twice per WatchdogSec
        assert len(inside) >= int((b - a) / (timeout_s / 2))
    last_before = max(f for f in feeds if f < t_stall)
    gap_over_fault = min(f for f in feeds if f >= t_recovered) - last_before
    assert gap_over_fault > timeout_s  # systemd would have killed and restarted the service
    assert link.notifier.send_errors == 0
    assert link.watchdog is not None and link.watchdog.unhealthy_ticks == 100
    assert t_unhealthy - t_stall == pytest.approx(3.0)


def test_status_rate_limited_but_latest_delivered(receiver: Receiver):
    link = ServiceLink(
        SdNotifier.from_env({"NOTIFY_SOCKET": receiver.env_name}), status_min_interval_s=0.5
    )
    for i in range(100):
        link.tick(
            i * TICK_S,
            healthy=True,
            drives_enabled=False,
            sensors_fresh=False,
            status=f"INIT tick {i}",
        )
    link.tick(
        100 * TICK_S + 0.5,
        healthy=True,
        drives_enabled=False,
        sensors_fresh=False,
        status="INIT tick 99",
    )
    got = receiver.drain()
    assert 4 <= len(got) <= 6 and got[0] == "STATUS=INIT tick 0"
    assert got[-1] == "STATUS=INIT tick 99"


CHILD = """
import time
from mower_ctl.sdnotify import ServiceLink
link = ServiceLink.from_env()
t0 = time.monotonic()
while (now := time.monotonic()) - t0 < 0.6:
    link.tick(now, healthy=True, drives_enabled=True, sensors_fresh=True, status="RUNNING")
    time.sleep(0.01)
link.stopping()
"""


def test_child_process_under_a_fake_service_manager(tmp_path: Path):
    """The environment a real systemd gives: the child reads it, feeds at WATCHDOG_USEC/2."""
    path = tmp_path / "n.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        sock.settimeout(10)
        env = {**os.environ, "NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "200000"}
        proc = subprocess.Popen([sys.executable, "-c", CHILD], env=env)
        got: list[tuple[float, str]] = []
        while not got or got[-1][1] != "STOPPING=1\nSTATUS=STOPPING":
            got.append((time.monotonic(), sock.recv(4096).decode()))
        assert proc.wait(10) == 0
    assert got[0][1] == "READY=1\nSTATUS=RUNNING"
    feeds = [ts for ts, m in got if m == "WATCHDOG=1"]
    assert len(feeds) >= 5
    assert max(b - a for a, b in zip(feeds, feeds[1:], strict=False)) < 0.2

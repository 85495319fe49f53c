"""Two processes on a SocketCAN channel: mower-sim (the world) and mower-ctl (the controller),
with candump recording the bus as an independent witness (tests/hil, ``make hil``).

Everything stays on this machine: the CAN channel is a vcan interface, the LiDAR packets go
to 127.0.0.1. Time dilation K (``MOWER_TIME_SCALE``) is passed to both processes; every
expectation on the wall clock below is written in controller time and multiplied by K.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from mower_base.clock import TIME_SCALE_ENV, time_scale_from_env

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
HIL_CONFIG = REPO / "config" / "hil.yaml"
CHANNEL = os.environ.get("HIL_CAN_CHANNEL", "vcan0")

# candump -L: "(seconds.micro) iface ID#DATA"
CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-F]{3,8})#([0-9A-F]*)")
STATUS_LINE = re.compile(r"^sim t\s+([0-9.]+) s,d\s+(-?[0-9.]+),\s*([-+][0-9.]+) m v\s+([0-9.]+)")


def time_scale() -> float:
    return time_scale_from_env()


def have_channel(channel: str = CHANNEL) -> bool:
    if not Path(f"/sys/class/net/{channel}").exists():
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):
        return False
    s.close()
    return True


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class Frame:
    t: float
    can_id: int
    data: bytes


def parse_candump(path: Path) -> list[Frame]:
    frames = []
    for line in path.read_text().splitlines():
        m = CANDUMP_LINE.match(line.strip())
        if m:
            frames.append(Frame(float(m.group(1)), int(m.group(3), 16), bytes.fromhex(m.group(4))))
    return frames


def times(frames: list[Frame], can_id: int, t0: float = -1.0, t1: float = 1e18) -> list[float]:
    return [f.t for f in frames if f.can_id == can_id and t0 <= f.t <= t1]


def median_period(ts: list[float]) -> float:
    return statistics.median(b - a for a, b in zip(ts, ts[1:], strict=False))


MOVED_M = 0.05  # mower-sim's robot has left its start (along the row)


class NeverMoved(AssertionError):
    """The robot stood at its start for a whole wait: a start-up that did not happen."""


@dataclass
class HilRun:
    """One HIL run in ``workdir``: start(), then wait/kill, then finish() -> summary."""

    workdir: Path
    faults: tuple[str, ...] = ()
    exit_when_still_s: float = 3.0
    duration_s: float = 120.0
    k: float = field(default_factory=time_scale)
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    t_kill: float | None = None
    t_dead: float | None = None

    def __post_init__(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.device_file = self.workdir / "devices.json"
        self.summary_file = self.workdir / "sim-summary.json"
        self.go_file = self.workdir / "controller-ready"
        self.candump_file = self.workdir / "candump.log"
        for stale in (self.device_file, self.summary_file, self.go_file):
            stale.unlink(missing_ok=True)
        self.lidar_port = free_udp_port()
        self.env = {
            **os.environ,
            TIME_SCALE_ENV: f"{self.k:g}",
            "PYTHONUNBUFFERED": "1",
            "PYTHONFAULTHANDLER": "1",
        }
        cfg = yaml.safe_load(HIL_CONFIG.read_text())
        cfg["drives"]["can"]["channel"] = CHANNEL
        cfg["lidar"]["bind_port"] = self.lidar_port
        cfg["gnss"]["port_file"] = str(self.device_file)
        cfg["imu"]["port_file"] = str(self.device_file)
        cfg["mission"]["state_dir"] = str(self.workdir / "state")  # a fresh run: autostart
        self.ctl_config = self.workdir / "hil.yaml"
        self.ctl_config.write_text(yaml.safe_dump(cfg, sort_keys=False))

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = open(self.workdir / f"{name}.out", "w")  # noqa: SIM115 (closed with the process)
        p = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=self.env, cwd=REPO)
        self.procs[name] = p
        return p

    def start(self) -> None:
        self._spawn("candump", ["candump", "-L", CHANNEL])
        time.sleep(0.5)
        # mower-sim's robot: the nominal rig, its drives wired as config/hil.yaml says
        # (tests/unit/test_rig.py holds the two to agreeing)
        argv = [
            str(BIN / "mower-sim"),
            "--can-interface", "socketcan",
            "--can-channel", CHANNEL,
            "--device-file", str(self.device_file),
            "--lidar-port", str(self.lidar_port),
            "--duration", f"{self.duration_s:g}",
            "--exit-when-still", f"{self.exit_when_still_s:g}",
            "--summary-json", str(self.summary_file),
            "--wait-for", str(self.go_file),
        ]  # fmt: skip
        for f in self.faults:
            argv += ["--fault", f]
        self._spawn("sim", argv)
        # mower-ctl's own entry point, its imports done before mower-sim's clock starts
        launcher = [sys.executable, "-m", "tests.hil.ctl_launcher"]
        self._spawn(
            "ctl",
            [
                *launcher,
                str(self.device_file),
                str(self.go_file),
                "--",
                "--config",
                str(self.ctl_config),
            ],
        )
        deadline = time.monotonic() + 60.0 + 30.0 * self.k
        while not self.go_file.exists():
            assert self.procs["sim"].poll() is None, self.log("sim")
            assert self.procs["ctl"].poll() is None, self.log("ctl")
            assert time.monotonic() < deadline, "mower-ctl and mower-sim did not come up"
            time.sleep(0.1)

    def log(self, name: str) -> str:
        p = self.workdir / f"{name}.out"
        return p.read_text(errors="replace")[-4000:] if p.exists() else ""

    def fusion_counters(self) -> dict[str, int]:
        """The pose filter's counters from mower-ctl's last journal line ("...; fusion {...}")."""
        text = (self.workdir / "ctl.out").read_text(errors="replace")
        m = re.findall(r"; fusion (\{[^}]*\})", text)
        assert m, "no fusion counters in ctl.out"
        return {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", m[-1])}

    def sim_status(self) -> tuple[float, float, float, float] | None:
        """The newest status line of mower-sim: (t, s, d, v)."""
        last = None
        for line in self.log("sim").splitlines():
            m = STATUS_LINE.match(line)
            if m:
                last = tuple(float(g) for g in m.groups())
        return last  # type: ignore[return-value]

    def wait_until_s(self, s_m: float, timeout_wall_s: float) -> None:
        """Until mower-sim's robot has passed ``s_m`` along the row. :class:`NeverMoved` if it
        stood at the start for the whole timeout (what the controller said is in the error)."""
        deadline = time.monotonic() + timeout_wall_s
        moved = False
        while True:
            st = self.sim_status()
            if st is not None and st[1] >= s_m:
                return
            moved = moved or (st is not None and abs(st[1]) >= MOVED_M)
            assert self.procs["sim"].poll() is None, "mower-sim ended early:\n" + self.log("sim")
            assert self.procs["ctl"].poll() is None, "mower-ctl ended early:\n" + self.log("ctl")
            if time.monotonic() >= deadline:
                logs = f"mower-ctl:\n{self.log('ctl')}\nmower-sim:\n{self.log('sim')[-1500:]}"
                if not moved:
                    raise NeverMoved(f"{self.workdir.name}: the robot never moved\n{logs}")
                raise AssertionError(f"s never reached {s_m} m\n{logs}")
            time.sleep(0.2)

    def start_until_s(self, s_m: float, timeout_wall_s: float) -> HilRun:
        """start(), then :meth:`wait_until_s`; the run whose robot got there.

        A robot that never left the start is a start-up that failed, which is not what the
        tests that call this check (test_paper_field_1_reaches_goal does, with no second
        chance): its logs are printed and one fresh run, in ``workdir/second-start``, is
        made. A robot that moved but fell short fails at once."""
        self.start()
        try:
            self.wait_until_s(s_m, timeout_wall_s)
            return self
        except NeverMoved as first:
            print(f"\nHIL start-up failed, one more run:\n{first}")
            self.close()
        again = HilRun(
            self.workdir / "second-start",
            faults=self.faults,
            exit_when_still_s=self.exit_when_still_s,
            duration_s=self.duration_s,
            k=self.k,
        )
        try:
            again.start()
            again.wait_until_s(s_m, timeout_wall_s)
        except BaseException:
            again.close()
            raise
        return again

    def kill_controller(self) -> None:
        self.t_kill = time.time()  # the signal is sent (the process may still run a moment)
        self.procs["ctl"].send_signal(signal.SIGKILL)
        self.procs["ctl"].wait(10)
        self.t_dead = time.time()  # reaped: nothing it sends can come after this

    def wait_sim(self, timeout_wall_s: float) -> dict:
        try:
            self.procs["sim"].wait(timeout_wall_s)
        except subprocess.TimeoutExpired:
            self.procs["sim"].send_signal(signal.SIGTERM)
            self.procs["sim"].wait(30)
        assert self.summary_file.exists(), self.log("sim")
        return json.loads(self.summary_file.read_text())

    def stop_controller(self, grace_wall_s: float) -> int | None:
        """SIGTERM (controlled stop); SIGKILL after the grace. The exit code, None if killed."""
        p = self.procs.get("ctl")
        if p is None or p.poll() is not None:
            return None if p is None else p.returncode
        p.send_signal(signal.SIGTERM)
        try:
            return p.wait(grace_wall_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)
            return None

    def close(self) -> list[Frame]:
        for name in ("ctl", "sim"):
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
        dump = self.procs.get("candump")
        if dump is not None and dump.poll() is None:
            time.sleep(0.3)
            dump.send_signal(signal.SIGINT)
            try:
                dump.wait(10)
            except subprocess.TimeoutExpired:
                dump.kill()
        src = self.workdir / "candump.out"
        if src.exists():
            src.replace(self.candump_file)
        return parse_candump(self.candump_file) if self.candump_file.exists() else []

"""``mower-sim``: a scenario's orchard and all its virtual devices as a standalone process.

The other end of every device of a real ``mower-ctl`` process (hardware-in-loop): the drive
emulators on a SocketCAN channel (vcan0 by default), the GNSS and the IMU on ptys (their
paths are printed and written to ``--device-file``, which the controller's ``port_file``
names), VLP-16 packets to 127.0.0.1:``--lidar-port``. The world advances in fixed steps of
simulation time paced on absolute deadlines of ``time.monotonic``.

The robot is the rig's (``--rig FILE``, sim_hw/rig.py), never the controller's configuration:
by default the nominal robot (mower_base.robot), its drives wired as config/hil.yaml's
controller expects them; ``--can-interface``/``--can-channel`` override the rig's bus.

Time dilation: with ``--time-scale K`` (default: ``MOWER_TIME_SCALE``, else 1) one second of
simulation time lasts K wall seconds, so every rate of the devices (LiDAR rpm, GNSS and IMU
rates, TPDO timers, heartbeats, the drives' consumer timeout) is K times slower on the wall
clock. The controller reads the same variable (``mower_base.clock.realtime_clock``).

On exit (SIGTERM, SIGINT, ``--duration``, or ``--exit-when-still``) it writes the truth as
JSON to ``--summary-json``: path length, collisions, row crossings, final pose, whether the
goal was reached, and what each drive emulator did (heartbeat loss, quick stop, faults).
It does not judge the run (the HIL tests do): exit 0 once it ran and ended, 1 when its devices
cannot open (no SocketCAN: the message says how to get vcan), 2 for bad usage or configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

from mower_base.clock import TIME_SCALE_ENV, time_scale_from_env
from mower_base.cmdline import (
    EXIT_BAD_USAGE,
    EXIT_OK,
    EXIT_RUN_FAILED,
    number_in,
    plain_text,
    run_command,
)
from mower_base.journal import configure_logging
from mower_base.params import ConfigError
from mower_base.rtproc import keep_freed_memory
from mower_base.scenario import CONFIG_DIR, load_scenario
from sim_hw.orchard import Fault, SimOrchard
from sim_hw.rig import CAN_INTERFACES, Rig, load_rig

log = logging.getLogger(__name__)

DEFAULT_SCENARIO = CONFIG_DIR / "scenarios" / "paper_field_1.yaml"
DEFAULT_DEVICE_FILE = "/tmp/mower-sim/devices.json"
GOAL_TOLERANCE_M = 0.25  # the controller's goal tolerance (0.15) plus the margin of --sim
STILL_MPS = 0.01
MOVED_M = 0.3


EPILOG = """\
--fault KIND@T[+D]: the kinds and their durations of mower-ctl --help.

exit codes:
  0    it ran and ended (SIGTERM/SIGINT, --duration, --exit-when-still); the summary
       says what happened, the HIL tests judge it
  1    its devices cannot open (no SocketCAN or no such CAN interface: the message says
       how to create vcan0; a LiDAR port in use)
  2    bad usage or configuration
  141  stdout was closed early (| head): ends quietly, as a tool killed by SIGPIPE
"""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mower-sim",
        description=plain_text(__doc__.split("\n\n")[0]),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--scenario",
        default=str(DEFAULT_SCENARIO),
        metavar="FILE",
        help="the orchard lane (default: paper_field_1)",
    )
    ap.add_argument(
        "--rig",
        metavar="FILE",
        help="the simulated robot (sim_hw/rig.py): true wheels, track, LiDAR mount, antenna, "
        "noise, drives on the bus (default: the nominal robot, wired as config/hil.yaml)",
    )
    ap.add_argument(
        "--can-interface",
        choices=CAN_INTERFACES,
        metavar="NAME",
        help="python-can interface: socketcan, virtual, ... (default: the rig's, socketcan)",
    )
    ap.add_argument("--can-channel", help="python-can channel (default: the rig's, vcan0)")
    ap.add_argument(
        "--device-file",
        default=DEFAULT_DEVICE_FILE,
        metavar="FILE",
        help=f"where the GNSS and IMU pty paths are written (default: {DEFAULT_DEVICE_FILE})",
    )
    ap.add_argument(
        "--lidar-port",
        type=number_in(1, 65535, kind=int),
        default=2368,
        help="UDP port on 127.0.0.1 the VLP-16 packets go to (default: 2368)",
    )
    ap.add_argument("--fault", action="append", default=[], metavar="KIND@T[+D]", help="repeatable")
    ap.add_argument(
        "--duration",
        type=number_in(0.0, low_open=True),
        default=None,
        metavar="S",
        help="end after S > 0 seconds of sim time (default: run until a signal)",
    )
    ap.add_argument(
        "--time-scale",
        type=number_in(1.0, 1000.0),
        default=None,
        metavar="K",
        help=f"time dilation factor in [1, 1000] (default: ${TIME_SCALE_ENV} or 1)",
    )
    ap.add_argument(
        "--step-ms",
        type=number_in(0.0, 100.0, low_open=True),
        default=10.0,
        help="world step in sim ms, in (0, 100] (default: 10)",
    )
    ap.add_argument(
        "--exit-when-still",
        type=number_in(0.0),
        default=None,
        metavar="S",
        help="exit once the vehicle, having moved, stood still this long (sim s, >= 0)",
    )
    ap.add_argument(
        "--wait-for",
        metavar="FILE",
        help="start the clock (t = 0) only once FILE exists: devices are up, the world waits "
        "for a controller that is slow to start (imports under emulation take minutes)",
    )
    ap.add_argument("--summary-json", metavar="FILE", help="the truth as JSON on exit")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    ap.add_argument("--quiet", action="store_true", help="no status lines")
    return ap


class Standalone:
    """The orchard stepped on the (dilated) wall clock until told to stop."""

    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.sc = load_scenario(args.scenario)
        rig = load_rig(args.rig) if args.rig else Rig()
        self.faults = tuple(Fault.parse(f) for f in args.fault)
        self.scale = (
            float(args.time_scale) if args.time_scale is not None else time_scale_from_env()
        )
        if not (math.isfinite(self.scale) and 1.0 <= self.scale <= 1000.0):
            raise ValueError(f"--time-scale: must be in [1, 1000] (got {self.scale})")
        r = dataclasses.replace
        bus = rig.drives.can
        bus = r(
            bus,
            interface=args.can_interface or bus.interface,
            channel=args.can_channel or bus.channel,
        )
        self.rig = rig = r(rig, drives=r(rig.drives, can=bus))
        Path(args.device_file).parent.mkdir(parents=True, exist_ok=True)
        self.orchard = SimOrchard(
            self.sc,
            rig,
            lidar_target=("127.0.0.1", int(args.lidar_port)),
            device_file=args.device_file,
            faults=self.faults,
            seed=args.seed,
        )
        self.stop_reason: str | None = None
        self.t_s = 0.0
        self.max_lag_s = 0.0
        self.late_steps = 0
        self.steps = 0
        self.trace: list[list[float]] = []  # t, s, d, speed at 10 Hz of sim time
        self.moved_since_start = False
        self.still_since: float | None = None
        self.max_speed_mps = 0.0
        self.wall_s = 0.0

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop_reason = signal.Signals(signum).name.lower()

    def run(self) -> dict:
        a = self.args
        dt = a.step_ms / 1000.0
        duration = a.duration if a.duration is not None else math.inf
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, self._on_signal)
        paths = json.loads(Path(self.orchard.device_file).read_text())
        bus = self.rig.drives.can
        print(
            f"mower-sim: {self.sc.name}; rig {a.rig or 'nominal'}; time scale {self.scale:g}; "
            f"CAN {bus.interface}:{bus.channel}; gnss {paths['gnss']}; imu {paths['imu']}; "
            f"lidar -> 127.0.0.1:{a.lidar_port}; devices {self.orchard.device_file}; "
            f"faults {[f'{f.kind}@{f.t_s:g}' for f in self.faults]}",
            flush=True,
        )
        if a.wait_for:
            while not Path(a.wait_for).exists() and self.stop_reason is None:
                time.sleep(0.05)
            print(f"mower-sim: {a.wait_for} exists: the clock starts", flush=True)
        wall0 = time.monotonic()
        next_trace = 0.0
        next_status = 0.0
        x0, y0 = self.orchard.vehicle.x_m, self.orchard.vehicle.y_m
        while self.stop_reason is None:
            if self.t_s >= duration - 1e-9:
                self.stop_reason = "duration"
                break
            self.orchard.step(self.t_s, self.t_s + dt)
            self.t_s += dt
            self.steps += 1
            v = self.orchard.vehicle
            speed = abs(v.speed_mps)
            self.max_speed_mps = max(self.max_speed_mps, speed)
            if self.t_s >= next_trace - 1e-9:
                s, d, _ = self.orchard.true_row_pose()
                self.trace.append([round(self.t_s, 3), round(s, 3), round(d, 3), round(speed, 4)])
                next_trace += 0.1
            if not self.moved_since_start and math.hypot(v.x_m - x0, v.y_m - y0) > MOVED_M:
                self.moved_since_start = True
            if speed < STILL_MPS:
                if self.still_since is None:
                    self.still_since = self.t_s
            else:
                self.still_since = None
            if (
                a.exit_when_still is not None
                and self.moved_since_start
                and self.still_since is not None
                and self.t_s - self.still_since >= a.exit_when_still
            ):
                self.stop_reason = "still"
                break
            due = wall0 + self.scale * self.t_s
            now = time.monotonic()
            lag = now - due
            if lag > 0:
                self.max_lag_s = max(self.max_lag_s, lag)
                if lag > self.scale * dt:
                    self.late_steps += 1
            else:
                time.sleep(-lag)
            if not a.quiet and now - wall0 >= next_status:
                next_status += 1.0
                s, d, _ = self.orchard.true_row_pose()
                print(
                    f"sim t {self.t_s:7.2f} s,d {s:6.2f},{d:+5.2f} m v {speed:4.2f} m/s "
                    f"lag {1e3 * max(lag, 0.0):6.1f} ms",
                    flush=True,
                )
        self.wall_s = time.monotonic() - wall0
        return self.summary()

    def summary(self) -> dict:
        o, sc = self.orchard, self.sc
        tr = o.truth
        s, d, yaw = o.true_row_pose()
        v = o.vehicle
        reached = math.dist((s, d), sc.goal) <= GOAL_TOLERANCE_M
        drives = {}
        for e in o.drives.nodes():
            drives[str(e.node_id)] = {
                "cia402": e.state.name,
                "nmt": e.nmt.name,
                "events": [
                    {"t_s": round(ev.t_s, 3), "what": ev.what, "detail": ev.detail}
                    for ev in e.events
                    if ev.what != "state" or "QUICK" in ev.detail or "FAULT" in ev.detail
                ],
                "states": [
                    {"t_s": round(ev.t_s, 3), "state": ev.detail}
                    for ev in e.events
                    if ev.what == "state"
                ],
            }
        return {
            "scenario": sc.name,
            "time_scale": self.scale,
            "exit": self.stop_reason,
            "reached_goal": reached,
            "collisions": tr.collisions,
            "row_crossings": tr.row_crossings,
            "path_length_m": tr.path_length_m,
            "min_clearance_m": tr.min_clearance_m if math.isfinite(tr.min_clearance_m) else None,
            "final_pose": {
                "s_m": s,
                "d_m": d,
                "yaw_row_rad": yaw,
                "x_m": v.x_m,
                "y_m": v.y_m,
                "speed_mps": v.speed_mps,
            },
            "moved": self.moved_since_start,
            "still_since_s": self.still_since,
            "max_speed_mps": self.max_speed_mps,
            "sim_time_s": self.t_s,
            "wall_time_s": self.wall_s,
            "steps": self.steps,
            "max_lag_ms": 1e3 * self.max_lag_s,
            "late_steps": self.late_steps,
            "faults": [f"{f.kind}@{f.t_s:g}" for f in self.faults],
            "drives": drives,
            "trace": self.trace,
        }

    def close(self) -> None:
        self.orchard.close()


def main(argv: list[str] | None = None) -> int:
    """The console script; returns the exit code (mower_base.cmdline)."""
    return run_command(lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    configure_logging()  # under systemd: each line with its journal priority
    args = build_parser().parse_args(argv)
    keep_freed_memory()  # a paced simulator must not stall on page faults either
    try:
        sim = Standalone(args)
    except (ConfigError, ValueError) as exc:
        print(f"mower-sim: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_USAGE
    except OSError as exc:  # no SocketCAN, no such CAN interface, the LiDAR port in use
        print(f"mower-sim: cannot open the devices: {exc}", file=sys.stderr, flush=True)
        return EXIT_RUN_FAILED
    try:
        summary = sim.run()
    finally:
        sim.close()
    print(
        f"mower-sim: {summary['scenario']}: exit {summary['exit']}; time scale "
        f"{summary['time_scale']:g}; reached goal {summary['reached_goal']}; path "
        f"{summary['path_length_m']:.2f} m; collisions {len(summary['collisions'])}; row "
        f"crossings {summary['row_crossings']}; final s,d {summary['final_pose']['s_m']:.2f},"
        f"{summary['final_pose']['d_m']:+.2f} m; sim {summary['sim_time_s']:.1f} s in "
        f"{summary['wall_time_s']:.1f} s wall; max lag {summary['max_lag_ms']:.0f} ms",
        flush=True,
    )
    if args.summary_json:
        p = Path(args.summary_json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(summary, indent=2) + "\n")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

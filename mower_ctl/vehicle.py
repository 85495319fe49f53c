"""``mower-ctl [--config FILE]``: the controller on the vehicle's real devices."""

from __future__ import annotations

import faulthandler
import logging
import signal
import sys
from pathlib import Path

from drivers.canopen_codec import SdoError
from drivers.motors import DriveError
from drivers.serial_port import DeviceNotFoundError
from mower_base import cmdline
from mower_base.clock import realtime_clock
from mower_ctl.app import Controller, open_devices
from mower_ctl.config import ConfigError, load_config
from mower_ctl.navigate import drivable_passes
from mower_ctl.safety import State

log = logging.getLogger(__name__)
STATUS_PERIOD_S = 1.0
DEFAULT_VEHICLE_CONFIG = Path("/etc/mower-ctl/mower.yaml")


def run_is_over(state: State, stop_asked: bool) -> bool:
    """A stop ends the run once the vehicle stands: after the controlled stop, or at once in
    FAULT (the drives were quick-stopped when it latched; shutdown disables them). Without a
    stop request nothing ends it: a latched fault waits for the operator's reset."""
    return state is State.STOPPED or (state is State.FAULT and stop_asked)


def run_vehicle(args) -> int:
    """The service's main: 0 after a controlled stop (mission complete, SIGTERM/SIGINT), 1 if
    the run ended in FAULT or a device could not open, 2 for a bad configuration."""
    faulthandler.enable()  # a watchdog SIGABRT leaves the hung loop's traceback in the journal
    path = Path(args.config) if args.config else DEFAULT_VEHICLE_CONFIG
    try:
        cfg = load_config(path)
        drivable_passes(cfg.mission.passes, cfg.site)  # a mission it could drive
    except ConfigError as exc:
        print(exc, file=sys.stderr, flush=True)
        return cmdline.EXIT_BAD_USAGE
    clock = realtime_clock()  # MOWER_TIME_SCALE=K dilates time (HIL under emulation)
    try:
        devices = open_devices(cfg, clock.now)
    except (OSError, ValueError) as exc:  # a socket that cannot bind, a bus that will not open
        print(f"mower-ctl: cannot open the devices of {path}: {exc}", file=sys.stderr, flush=True)
        return cmdline.EXIT_RUN_FAILED
    ctl = Controller(cfg, cfg.site, cfg.mission.row_width_m, devices)
    stop = {"reason": None}

    def on_signal(signum: int, _frame: object) -> None:
        stop["reason"] = signal.Signals(signum).name.lower()

    reset = {"asked": False}

    def on_reset(_signum: int, _frame: object) -> None:  # systemctl kill -s USR1 mower-ctl
        reset["asked"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, on_reset)
    try:
        ctl.start(clock.now())
    except (DeviceNotFoundError, DriveError, SdoError, OSError) as exc:
        print(f"mower-ctl: start failed ({path}): {exc}", file=sys.stderr, flush=True)
        ctl.shutdown()
        devices.close()
        return cmdline.EXIT_RUN_FAILED
    ctl.begin_mission()

    status = {"next_s": clock.now()}

    def should_stop() -> bool:
        now = clock.now()
        if now >= status["next_s"]:  # once a second into the journal (what --sim prints)
            status["next_s"] = now + STATUS_PERIOD_S
            log.info("%s", ctl.status_line(now))
        if reset["asked"]:
            reset["asked"] = False
            ctl.reset_fault()
        if stop["reason"]:
            ctl.request_stop(stop["reason"])
            stop["asked"] = stop["reason"]
            stop["reason"] = None
        return run_is_over(ctl.decision.state, bool(stop.get("asked")))

    try:
        ctl.loop.run(clock, should_stop)
    finally:
        ctl.shutdown()
        devices.close()
        log.info(
            "end: %s; fusion %s; odometry %s",
            ctl.status_line(clock.now()),
            ctl.ekf.counters,
            ctl.odometry.counters,
        )
    return cmdline.EXIT_RUN_FAILED if ctl.decision.state is State.FAULT else cmdline.EXIT_OK

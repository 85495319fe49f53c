"""``mower-ctl [--config FILE]``: the controller on the vehicle's real devices.

It comes up to IDLE (drives enabled at zero speed, blade off, sensors and pose live) and
nothing moves until an operator's start. ``mission.autostart`` starts by itself, but never
after an unclean end: a marker in ``mission.state_dir`` is written when a run begins and
removed only when it ends with exit code 0, so after a crash, a SIGKILL, a watchdog abort,
a power cut or a run that ended in FAULT the next start waits IDLE (and says why).
"""

from __future__ import annotations

import faulthandler
import logging
import os
import signal
import time
from pathlib import Path

from drivers.canopen_codec import SdoError
from drivers.motors import DriveError
from drivers.ntrip_config import read_password as read_ntrip_password
from drivers.serial_port import DeviceNotFoundError
from mower_base import cmdline
from mower_base.clock import realtime_clock
from mower_base.journal import print_error
from mower_ctl.app import Controller, attach_operator, open_devices, with_operator
from mower_ctl.commands import Command, CommandRequest
from mower_ctl.config import ConfigError, load_config
from mower_ctl.config.operator import read_password
from mower_ctl.navigate import drivable_passes
from mower_ctl.recording.session import (
    start_vehicle_recording,
    stop_recording,
    supervisor_input,
)
from mower_ctl.safety import State

log = logging.getLogger(__name__)
STATUS_PERIOD_S = 1.0
DEFAULT_VEHICLE_CONFIG = Path("/etc/mower-ctl/mower.yaml")
RUN_MARKER = "run-under-way"


def begin_run(state_dir: Path) -> str | None:
    """Note that a run is under way; the reason an autostart must not happen, or None.

    The marker left by the last run means it did not end cleanly. A state directory that
    cannot be written also forbids an autostart: nobody could tell the next time."""
    marker = state_dir / RUN_MARKER
    try:
        state_dir.mkdir(parents=True, exist_ok=True)
        previous = marker.read_text(encoding="utf-8").strip() if marker.exists() else None
        marker.write_text(f"pid {os.getpid()} started {time.time():.0f}\n", encoding="utf-8")
    except OSError as exc:
        return f"cannot note the run in {state_dir}: {exc.strerror}"
    if previous is not None:
        return f"the last run did not end cleanly (crash, kill, watchdog or fault: {previous})"
    return None


def end_run(state_dir: Path) -> None:
    """The run ended cleanly (exit code 0): the next one may start by itself."""
    try:
        (state_dir / RUN_MARKER).unlink(missing_ok=True)
    except OSError as exc:
        log.warning("cannot remove the run marker in %s: %s", state_dir, exc.strerror)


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
        cfg = with_operator(load_config(path, vehicle=True), args.broker, args.robot_id)
        drivable_passes(cfg.mission.passes, cfg.site)  # a mission it could drive
    except ConfigError as exc:
        print_error(str(exc))
        return cmdline.EXIT_BAD_USAGE
    try:  # the secrets the configuration names: a file it cannot read is configuration
        if cfg.ntrip.url:
            read_ntrip_password(cfg.ntrip.password_file)
        if cfg.operator.broker_url:
            read_password(cfg.operator.password_file)
    except OSError as exc:
        print_error(f"mower-ctl: {path}: a password file cannot be read: {exc}")
        return cmdline.EXIT_BAD_USAGE
    clock = realtime_clock()  # MOWER_TIME_SCALE=K dilates time (HIL under emulation)
    try:
        devices = open_devices(cfg, clock.now)
    except (OSError, ValueError) as exc:  # a socket that cannot bind, a bus that will not open
        print_error(f"mower-ctl: cannot open the devices of {path}: {exc}")
        return cmdline.EXIT_RUN_FAILED
    ctl = Controller(
        cfg,
        cfg.site,
        cfg.mission.row_width_m,
        devices,
        end_on_complete=cfg.mission.on_complete == "end",
    )
    stop = {"reason": None}

    def on_signal(signum: int, _frame: object) -> None:
        stop["reason"] = signal.Signals(signum).name.lower()

    def on_reset(_signum: int, _frame: object) -> None:  # systemctl kill -s USR1 mower-ctl
        ctl.inbox.offer(CommandRequest(Command.RESET, "SIGUSR1", "signal", clock.now()))

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, on_reset)
    recorder = start_vehicle_recording(ctl, cfg.site, clock.now)  # before the drives start
    try:
        ctl.start(clock.now())
    except (DeviceNotFoundError, DriveError, SdoError, OSError) as exc:
        print_error(f"mower-ctl: start failed ({path}): {exc}")
        ctl.shutdown()
        if recorder is not None:
            stop_recording(recorder, ctl)
        devices.close()
        return cmdline.EXIT_RUN_FAILED
    try:
        link = attach_operator(ctl, cfg.site, clock.now)
    except ValueError as exc:  # its password file cannot be read
        print_error(f"mower-ctl: {path}: {exc}")
        ctl.shutdown()
        devices.close()
        return cmdline.EXIT_BAD_USAGE
    state_dir = Path(cfg.mission.state_dir)
    unclean = begin_run(state_dir)  # the devices are up: from here on a run is under way
    # up to IDLE: nothing moves until an operator's start, or the configured autostart
    if cfg.mission.autostart and unclean is None:
        log.info("autostart: the mission starts once every sensor is live")
        supervisor_input(recorder, ctl, clock.now(), "start")
    elif cfg.mission.autostart:
        log.warning("autostart skipped: %s; waiting IDLE for a start", unclean)

    status = {"next_s": clock.now()}

    def should_stop() -> bool:
        now = clock.now()
        if now >= status["next_s"]:  # once a second into the journal (what --sim prints)
            status["next_s"] = now + STATUS_PERIOD_S
            log.info("%s", ctl.status_line(now))
        if stop["reason"]:
            supervisor_input(recorder, ctl, now, "request_stop", stop["reason"])
            stop["asked"] = stop["reason"]
            stop["reason"] = None
        return run_is_over(ctl.decision.state, bool(stop.get("asked")))

    try:
        ctl.loop.run(clock, should_stop)
    finally:
        ctl.shutdown()
        if link is not None:
            link.close()
        if recorder is not None:
            stop_recording(recorder, ctl)
        devices.close()
        log.info(
            "end: %s; fusion %s; odometry %s",
            ctl.status_line(clock.now()),
            ctl.ekf.counters,
            ctl.odometry.counters,
        )
    if ctl.decision.state is State.FAULT:
        return cmdline.EXIT_RUN_FAILED
    end_run(state_dir)
    return cmdline.EXIT_OK

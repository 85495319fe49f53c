"""The composition root: configuration -> drivers + the tick's stages + the loop.

The only module of the controller that imports drivers. Each tick is one :class:`Frame`
(frame.py) filled by the stages in order: the drivers drained without blocking
(:func:`drain`); the pose (localize.py); the scan's sight (sight.py); the path and the wanted
wheel speeds (navigate.py); the supervisor and the gate (guard.py); the drives' command
(:class:`Actuator`). ``Controller`` composes them and keeps no tick data of theirs. The same
object runs on the vehicle (``run_realtime``) and in lockstep simulation (the simulator calls
``loop.tick``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.canbus import open_bus
from drivers.gnss import GnssDriver
from drivers.imu import ImuDriver
from drivers.lidar import LidarReceiver
from drivers.motors import DriveSet
from drivers.ntrip import NtripClient
from drivers.ntrip_config import read_password as read_ntrip_password
from drivers.odometry import SkidSteerOdometry
from drivers.tap import Tap
from mower_base.messages import GnssFix
from mower_base.scenario import World
from mower_ctl.commands import Command, CommandInbox, CommandRequest, CommandResult
from mower_ctl.config import Config, ConfigError
from mower_ctl.events import EventLog, fix_type
from mower_ctl.frame import Action, Drained, Frame, Guarded, ScanOutcome, Seen, Sent
from mower_ctl.fusion import PoseEkf
from mower_ctl.geo import LocalFrame, RowFrame
from mower_ctl.guard import Guard
from mower_ctl.localize import Localizer
from mower_ctl.loop import Loop, Task
from mower_ctl.mqtt_link import MqttLink
from mower_ctl.navigate import Navigator, drivable_passes, row_pose, zone_path
from mower_ctl.operator_api import Reporter
from mower_ctl.operator_view import block_map, lane_map
from mower_ctl.perception import RowGeometry
from mower_ctl.rowfit import LaneTrunks
from mower_ctl.safety import SENSOR_LOSS, STOPPED_SPEED_MPS, Decision, Reason, State
from mower_ctl.sdnotify import ServiceLink
from mower_ctl.sight import Sight

log = logging.getLogger(__name__)
# a command decided this tick: the request, accepted, and what it does or why not
Decided = tuple[CommandRequest, bool, str]

LOOP_PERIOD_S = 0.02
FUSED_TRACK_MAX = 180_000  # one hour of fused poses at 50 Hz


@dataclass
class Devices:
    lidar: LidarReceiver
    gnss: GnssDriver
    imu: ImuDriver
    drives: DriveSet
    odometry: SkidSteerOdometry
    ntrip: NtripClient | None = None  # RTK corrections (cfg.ntrip.url), to the GNSS driver
    # a recorder's raw taps by stream name (attach_taps); None: nothing is tapped
    taps: dict[str, Tap] | None = None

    def close(self) -> None:
        if self.ntrip is not None:
            self.ntrip.close()
        self.lidar.close()
        self.gnss.close()
        self.imu.close()
        self.drives.bus.shutdown()


def open_devices(
    cfg: Config,
    clock: Callable[[], float],
    sleep: Callable[[float], None] | None = None,
    lidar_overrides: dict | None = None,
) -> Devices:
    """Open every device of the configuration (real OS interfaces, also in simulation)."""
    # the poll's budget in the loop's own time: dilated with it under MOWER_TIME_SCALE (HIL
    # under emulation), and in lockstep simulation no wall clock at all (the cap bounds it)
    lidar = LidarReceiver(cfg.lidar, clock=clock, timer=clock, **(lidar_overrides or {}))
    gnss = GnssDriver(cfg.gnss)
    imu = ImuDriver(cfg.imu)
    bus = open_bus(cfg.drives.can)
    drives = DriveSet.from_config(cfg.drives, bus, clock=clock, sleep=sleep)
    # started with the devices (Controller.start); OSError: its password file
    ntrip = (
        NtripClient(cfg.ntrip, read_ntrip_password(cfg.ntrip.password_file))
        if (cfg.ntrip.url)
        else None
    )
    odometry = SkidSteerOdometry.from_config(cfg.drives)
    return Devices(lidar, gnss, imu, drives, odometry, ntrip)


RAW_STREAMS = ("lidar", "gnss_rx", "gnss_tx", "imu_rx", "can_rx", "can_tx", "ntrip")


def attach_taps(dev: Devices) -> dict[str, Tap]:
    """Tap every transport (drivers/tap.py): each tick's ``Drained.raw`` then holds what
    they read and wrote, by stream (RAW_STREAMS), with the loop's times."""
    taps = {name: Tap() for name in RAW_STREAMS}
    dev.lidar.tap = taps["lidar"]
    dev.gnss.reader.tap, dev.gnss.reader.tx_tap = taps["gnss_rx"], taps["gnss_tx"]
    dev.imu.reader.tap = taps["imu_rx"]
    dev.drives.link.rx_tap, dev.drives.link.tx_tap = taps["can_rx"], taps["can_tx"]
    dev.taps = taps
    return taps


def take_taps(dev: Devices) -> tuple[tuple[str, tuple], ...]:
    """What the taps hold, by stream (streams with nothing left out)."""
    if dev.taps is None:
        return ()
    return tuple((name, items) for name, tap in dev.taps.items() if (items := tap.take()))


def with_operator(cfg: Config, broker: str | None, robot_id: str | None) -> Config:
    """The configuration with the command line's ``--broker`` and ``--robot-id``;
    ConfigError names a bad one."""
    change = {k: v for k, v in (("broker_url", broker), ("robot_id", robot_id)) if v is not None}
    if not change:
        return cfg
    try:
        return dataclasses.replace(cfg, operator=dataclasses.replace(cfg.operator, **change))
    except ValueError as exc:
        raise ConfigError([f"--broker/--robot-id: {exc}"]) from None


def attach_operator(ctl: Controller, site: World, clock: Callable[[], float]) -> MqttLink | None:
    """The operator link of ``cfg.operator`` (None without a broker), started: its sink
    publishes each frame, its policy may pause the supervisor. ValueError: its password file
    cannot be read."""
    cfg = ctl.cfg.operator
    if not cfg.broker_url:
        return None
    reporter = Reporter(
        cfg.robot_id,
        LocalFrame.from_world(site),
        ctl.supervisor,
        clock(),
        rows=lambda: ctl.rows,
        cruise_mps=ctl.cfg.control.cruise_mps,
    )
    link = MqttLink(
        cfg,
        ctl.inbox,
        reporter,
        clock,
        lambda: ctl.telemetry.nearest_obstacle_m,
        site_map=site_map(ctl, site),
        cut_width_m=ctl.cfg.mission.cut_width_m,
    )
    ctl.add_frame_sink("operator", link.sink)
    ctl.link_lost = link.lost
    link.start()
    return link


def site_map(ctl: Controller, site: World) -> dict:
    """The operator page's ``map`` (operator_view.py): the block's plan when the navigator
    drives one, else the site's lane and the mission's passes."""
    c = ctl.cfg
    plan = getattr(ctl.navigator, "plan", None)
    if plan is not None:
        return block_map(c.operator.robot_id, plan, c.mission.outline, c.mission.cut_width_m)
    nav = ctl.navigator
    d = site.datum
    return lane_map(
        c.operator.robot_id,
        (d.lat_deg, d.lon_deg, d.alt_m),
        nav.rows,
        site.row_length_m,
        nav.row_width_m,
        site.tree_spacing_m,
        [(tuple(p.start), tuple(p.end)) for p in nav.passes],
        c.mission.outline,
        c.mission.cut_width_m,
    )


def drain(dev: Devices, now: float) -> Drained:
    """Everything the drivers have, without blocking (each poll is bounded)."""
    scans = tuple(dev.lidar.poll(now))
    age = None
    if dev.ntrip is not None:  # the corrections first: this poll writes them
        rtcm = dev.ntrip.take()
        if rtcm and dev.taps is not None:
            dev.taps["ntrip"].append((now, rtcm))
        dev.gnss.send_rtcm(rtcm, now)
    gnss = tuple(dev.gnss.poll(now))
    if dev.ntrip is not None:
        age = dev.gnss.correction_age_s(now)
        fixes = [m for m in gnss if isinstance(m, GnssFix)]
        if fixes:
            dev.ntrip.offer_fix(fixes[-1])
    imu = tuple(dev.imu.poll(now))
    wheels = tuple(dev.drives.poll(now))
    return Drained(
        scans=scans,
        gnss=gnss,
        imu=imu,
        wheels=wheels,
        odometry=dev.odometry.update(wheels),
        lidar_flooded=dev.lidar.flooded,
        correction_age_s=age,
        raw=take_taps(dev),
    )


class Actuator:
    """The gated command to the drives: wheel speeds and blade, the quick stop on entering
    FAULT, and the drives disabled once a controlled stop has come to rest."""

    def __init__(self, cfg: Config, drives: DriveSet):
        self.cfg = cfg
        self.drives = drives
        self._faulted_handled = False

    def apply(self, g: Guarded, speed_mps: float | None, now: float) -> Sent:
        d, drives = g.decision, self.drives
        sent = Sent(Action.HOLD)
        if d.state is State.FAULT:
            if not self._faulted_handled:
                drives.quick_stop()
                self._faulted_handled = True
                sent = Sent(Action.QUICK_STOP)
        else:
            self._faulted_handled = False
            if drives.started:
                blade = self.cfg.drives.blade
                rpm = blade.rpm if (g.gated.blade_on and blade is not None) else 0.0
                drives.command(g.gated.left_mps, g.gated.right_mps, rpm)
                sent = Sent(Action.COMMAND, g.gated.left_mps, g.gated.right_mps, rpm)
        finished = (
            d.state is State.STOPPING
            and speed_mps is not None
            and abs(speed_mps) < STOPPED_SPEED_MPS
        )
        if finished:
            self.shutdown()
        drives.tick(now)
        if finished:
            return Sent(sent.action, sent.left_mps, sent.right_mps, sent.blade_rpm, True)
        return sent

    def shutdown(self) -> None:
        """Drives disabled and the bus left quiet (after a controlled stop, or at once)."""
        self.drives.command(0.0, 0.0)
        self.drives.stop()


@dataclass
class Telemetry:
    """What the controller did, for the status line and the run summary."""

    # the fused track for plots: bounded, so a vehicle that runs for days does not grow
    fused_xy: deque = field(default_factory=lambda: deque(maxlen=FUSED_TRACK_MAX))
    scans: int = 0
    blind_scans: int = 0  # came, but could not prove they see (mower_ctl/visibility.py)
    blind_reason: str = ""  # of the newest blind scan
    obstacles: int = 0
    nearest_obstacle_m: float = math.inf
    last_command: tuple[float, float] = (0.0, 0.0)
    blade_on: bool = False
    pass_index: int = 0
    mission_done: bool = False
    correction_age_max_s: float | None = None  # the oldest the corrections were (NTRIP)


class Controller:
    """The tick's stages composed in one fixed-rate loop; ``frame`` is the tick in flight
    (or the last one, between ticks)."""

    def __init__(
        self,
        cfg: Config,
        site: World,
        row_width_m: float,
        devices: Devices,
        service: ServiceLink | None = None,
        *,
        autostart: bool = False,
        end_on_complete: bool | None = None,
        navigator=None,
    ):
        """``autostart``: the simulation's way, the mission starts without a command (and
        after a fault reset); otherwise IDLE waits for a start (the vehicle). The last pass
        ends the run with ``end_on_complete`` (default: as ``autostart``), else the robot
        returns to IDLE. ``navigator``: one of the mission's own (a block's,
        mower_ctl/mission/drive.py) instead of the row passes of ``cfg.mission``."""
        self.cfg = cfg
        self.end_on_complete = autostart if end_on_complete is None else end_on_complete
        self.service = service if service is not None else ServiceLink.from_env()
        self.dev = devices
        self.rows = RowFrame.from_world(site)
        self.row_width_m = row_width_m
        geometry = RowGeometry(
            site.row_origin_enu_m[0],
            site.row_origin_enu_m[1],
            site.row_bearing_deg,
            row_width_m,
            LaneTrunks.of_site(site),  # the site's rows
        )
        self.localizer = Localizer(PoseEkf.from_config(cfg, site.datum), self.rows)
        self.sight = Sight(cfg, self.rows, geometry)
        if navigator is None:
            passes = drivable_passes(cfg.mission.passes, site, self.rows)
            navigator = Navigator(cfg, self.rows, row_width_m, passes)
        self.navigator = navigator
        self.guard = Guard(cfg, self.rows, autostart=autostart)
        # operators' commands (network threads offer, the tick's start takes: commands.py)
        self.inbox = CommandInbox(cfg.operator.command_queue)
        # the operator link's policy, asked each tick: True pauses (no broker for too long)
        self.link_lost: Callable[[float], bool] | None = None
        self._pending_reset: CommandRequest | None = None
        self._mission_ended = False  # aborted: a start begins the mission again
        self.actuator = Actuator(cfg, devices.drives)
        self.telemetry = Telemetry()
        self.events = EventLog()
        self.frame = Frame(t_s=-math.inf, started_perf_s=time.perf_counter())
        self._decision: Decision = self.guard.supervisor.last
        self._prev_tick_s: float | None = None
        self._last_seen: Seen | None = None  # the last tick's sight product
        self.loop = Loop(
            LOOP_PERIOD_S,
            [
                Task("sense", LOOP_PERIOD_S, 0.004, self._sense),
                Task("perceive", LOOP_PERIOD_S, 0.012, self._perceive),
                Task("control", LOOP_PERIOD_S, 0.003, self._control),
                # the LiDAR's packets decoded once the command is on the bus: the poll that
                # completes a scan then leaves little for perception to decode
                Task("decode", LOOP_PERIOD_S, 0.003, lambda _now: devices.lidar.decode_ahead()),
                # after the command is on the bus: a new scan's obstacles reach the field
                # one tick later, and a grid rebuild never delays a command
                Task("replan", cfg.control.replan_period_s, 0.03, self._replan),
            ],
            # our heartbeat between tasks, not only once a tick: one slow tick (a first grid
            # build under emulation) must not starve the drives' consumer timeout; a hung
            # task still does, and the drives stop by themselves
            after_each=devices.drives.keep_alive,
            after_tick=self._tick_done,
        )
        # called with each complete frame at the end of its tick, in the loop's thread: a
        # sink must not block (a recorder or a broker client puts it in a bounded queue); one
        # that raises is counted by name and logged, and the tick goes on (add_frame_sink)
        self._sinks: dict[str, Callable[[Frame], None]] = {}
        self.sink_errors: dict[str, int] = {}
        if self.navigator.rows is not self.rows:  # a block's: its first leg's frame and lane
            # from the first tick (the first tick's sight was in the site's frame otherwise)
            nav = self.navigator
            self._use_rows(nav.rows, nav.row_width_m, nav.lane_geometry)

    # ------------------------------------------------------------ what others read

    @property
    def decision(self) -> Decision:
        """The supervisor's newest decision."""
        return self._decision

    @property
    def pose(self):
        loc = self.frame.localized
        return loc.pose if loc is not None else None

    @property
    def ekf(self) -> PoseEkf:
        return self.localizer.ekf

    @property
    def odometry(self) -> SkidSteerOdometry:
        return self.dev.odometry

    @property
    def supervisor(self):
        return self.guard.supervisor

    @property
    def planner(self):
        return self.navigator.planner

    # ------------------------------------------------------------ start and stop

    def start(self, now_s: float, drive_timeout_s: float = 5.0) -> None:
        """Open the serial devices and bring up the drives (blocking, with timeouts)."""
        self.dev.gnss.start(now_s)
        if self.dev.ntrip is not None:
            self.dev.ntrip.start()
        self.dev.imu.start(now_s)
        self.dev.drives.start(drive_timeout_s)
        self.dev.lidar.flush()  # what queued meanwhile is stale: the loop starts fresh

    def reset_fault(self) -> bool:
        """The operator's explicit reset: clear the drives' faults, re-enable them, and leave
        FAULT if nothing faulty remains (the supervisor re-checks every input next tick)."""
        if not self.guard.ask_reset(self._prev_tick_s or 0.0):
            return False
        self.dev.drives.reset_fault()
        self.dev.drives.enable()
        log.warning("fault reset by the operator: waiting for the drives to clear it")
        return True

    def request_stop(self, reason: Reason | str) -> None:
        if self.supervisor.state is not State.STOPPING:
            self.service.stopping(f"STOPPING ({reason})")
        self.supervisor.request_stop(reason)

    def shutdown(self) -> None:
        """Drives disabled and the bus left quiet (after a controlled stop, or at once)."""
        self.actuator.shutdown()

    # ------------------------------------------------------------ the tasks

    def _sense(self, now: float) -> None:
        f = self.frame = Frame(t_s=now, started_perf_s=time.perf_counter())
        f.commands = self.inbox.take()  # at the tick boundary: none lands mid-tick
        f.drained = drain(self.dev, now)
        last_seen = self._last_seen
        rows = last_seen.row_fit if last_seen is not None else None  # the last tick's scan
        f.localized = self.localizer.update(f.drained, now, rows)

    def _perceive(self, now: float) -> None:
        f = self.frame
        path = zone_path(
            self._decision.state, self.navigator.reference_sd, f.localized.pose, self.rows
        )
        f.seen = self.sight.update(f.drained.scan, f.drained.lidar_flooded, f.localized, path, now)
        self._last_seen = f.seen  # its row fit is the next tick's pose stage's

    def _control(self, now: float) -> None:
        f = self.frame
        dt = LOOP_PERIOD_S if self._prev_tick_s is None else max(now - self._prev_tick_s, 1e-3)
        self._prev_tick_s = now
        decided = self._operate(f.commands)
        f.tracking = self.navigator.track(f.localized.pose, f.seen, self._decision, dt, now)
        if self.navigator.rows is not self.rows:  # a block's next pass: its lane's frame
            self._use_rows(
                self.navigator.rows, self.navigator.row_width_m, self.navigator.lane_geometry
            )
        if self.navigator.row_end_mismatch:  # a block's map is wrong here
            self.request_stop(Reason.ROW_END_MISMATCH)
        if f.tracking.mission_complete_now:
            if self.end_on_complete:
                self.request_stop(Reason.MISSION_COMPLETE)
            else:
                self.supervisor.stop_to_idle(Reason.MISSION_COMPLETE)
        f.drives_health = self.dev.drives.health(now)
        f.guarded = self.guard.update(
            now,
            f.localized,
            f.seen,
            f.tracking,
            f.drives_health,
            self.dev.drives.started,
            f.drained.lidar_flooded,
            self.link_lost is not None and self.link_lost(now),
            f.drained.correction_age_s,
        )
        self._decision = f.guarded.decision
        # the fix as the supervisor took it: 0 once the last used one is stale (guard.py)
        event = self.events.update(now, self._decision, f.guarded.inputs.gnss_quality)
        if event is not None:  # once, at the tick it happens (events.py)
            log.log(event[0], "%s", event[1])
        f.results = self._results(decided, f.guarded.reset_outcome, now)
        f.sent = self.actuator.apply(f.guarded, f.localized.pose.speed_mps, now)
        if f.sent.shutdown:
            self.supervisor.finished_stopping()
        self._notify(now, f)
        self._account(f)

    def _use_rows(self, rows: RowFrame, width_m: float, lane) -> None:
        """The navigator's new frame for every stage; ``lane`` (origin, bearing, width, mapped
        trunks in ENU, every tree of the block in ENU) is where perception finds the rows'
        trunks."""
        self.rows, self.row_width_m = rows, width_m
        self.localizer.rows = self.guard.rows = rows
        (x0, y0), bearing, lane_width_m, trunks_enu, trees_enu = lane
        geometry = RowGeometry(x0, y0, bearing, lane_width_m, trees_enu_m=trees_enu)
        geometry = replace(geometry, trunks=LaneTrunks.from_enu(geometry.frame, trunks_enu))
        self.sight.use_rows(rows, geometry)

    def _operate(self, requests: tuple[CommandRequest, ...]) -> list[Decided]:
        """The tick's commands against the supervisor and the mission, before navigation:
        (request, accepted, why) each; a reset's answer waits for the drives (_results)."""
        out = []
        for r in requests:
            if r.command is Command.MARK:  # for the recording; the robot carries on
                out.append((r, True, "marked: a recording keeps the time around it"))
                continue
            if r.command is Command.RESET:
                if self._pending_reset is not None:
                    out.append((r, False, "a reset already waits for the drives"))
                elif self.reset_fault():
                    self._pending_reset = r
                else:
                    out.append((r, False, f"no fault latched ({self.supervisor.state.value})"))
                continue
            ok, why = self.supervisor.command(r.command.value)
            if ok and r.command is Command.ABORT:
                self._mission_ended = True
            if (
                ok
                and r.command is Command.START
                and (self._mission_ended or self.navigator.mission_done)
            ):
                self.navigator.restart()
                self._mission_ended = False
            out.append((r, ok, why))
        return out

    def _results(
        self,
        decided: list[Decided],
        reset_outcome: tuple[bool, str] | None,
        now: float,
    ) -> tuple[CommandResult, ...]:
        if reset_outcome is not None and self._pending_reset is not None:
            decided.append((self._pending_reset, *reset_outcome))
            self._pending_reset = None
        state = self._decision.state.value
        results = []
        for r, ok, why in decided:
            log.log(
                logging.INFO if ok else logging.WARNING,
                "command %s (id %s, from %s) %s: %s",
                r.command.value,
                r.id,
                r.source or "-",
                "accepted" if ok else "refused",
                why,
            )
            results.append(CommandResult(r.id, r.command.value, ok, why, now, state, r.received_s))
        return tuple(results)

    def _replan(self, now: float) -> None:
        f = self.frame
        f.replanned = self.navigator.replan(f.localized.pose, f.seen, now)

    def add_frame_sink(self, name: str, sink: Callable[[Frame], None]) -> None:
        """Give each complete frame to ``sink`` at the end of its tick. A sink that raises
        never stops the robot: its errors are counted in ``sink_errors[name]`` and logged (the
        first with its traceback, then every 1000th), and it is called again next tick."""
        if name in self._sinks:
            raise ValueError(f"a frame sink named {name!r} is already attached")
        self._sinks[name] = sink
        self.sink_errors[name] = 0

    def _tick_done(self) -> None:
        for name, sink in self._sinks.items():
            try:
                sink(self.frame)
            except Exception:
                n = self.sink_errors[name] = self.sink_errors[name] + 1
                if n == 1:
                    log.exception("frame sink %s failed (the loop goes on)", name)
                elif n % 1000 == 0:
                    log.error("frame sink %s has failed %d times", name, n)

    def _account(self, f: Frame) -> None:
        """The run's summary from this tick's frame."""
        t, seen, g = self.telemetry, f.seen, f.guarded
        t.fused_xy.append((f.localized.pose.x_m, f.localized.pose.y_m))
        t.scans += len(f.drained.scans)
        t.blind_scans = self.sight.scans_blind
        t.blind_reason = seen.blind_reason
        if seen.outcome is ScanOutcome.PERCEIVED:
            t.obstacles = seen.obstacles_now
        t.last_command = (g.gated.left_mps, g.gated.right_mps)
        t.blade_on = g.gated.blade_on
        age = f.drained.correction_age_s
        if age is not None and math.isfinite(age):
            t.correction_age_max_s = max(t.correction_age_max_s or 0.0, age)
        t.pass_index = f.tracking.pass_index
        t.mission_done = f.tracking.mission_done
        if len(seen.obstacles_sd):
            rp = row_pose(self.rows, f.localized.pose)
            sd, radii = seen.obstacles_sd, seen.radii_m
            dist = np.hypot(sd[:, 0] - rp.s_m, sd[:, 1] - rp.d_m)
            t.nearest_obstacle_m = float(dist.min() - radii.min())
        else:
            t.nearest_obstacle_m = math.inf

    def _notify(self, now: float, f: Frame) -> None:
        """systemd: READY once the drives are enabled and every sensor is fresh; WATCHDOG
        only from a tick that kept its period (a stalled loop stops feeding); STATUS."""
        d = f.guarded.decision
        busy = time.perf_counter() - f.started_perf_s
        stale = any(r in SENSOR_LOSS for r in d.reasons)
        self.service.tick(
            now,
            healthy=busy < LOOP_PERIOD_S,
            drives_enabled=self.dev.drives.started,
            sensors_fresh=not stale and d.state is not State.INIT,
            status=d.state.value + (f" ({d.text})" if d.reasons else ""),
        )

    # ------------------------------------------------------------ status

    def correction_age_s(self) -> float | None:
        """Seconds since the last good RTK correction written to the receiver; None without
        a correction source (no NTRIP client), inf before the first frame."""
        drained = self.frame.drained
        return drained.correction_age_s if drained is not None else None

    def status_line(self, now: float) -> str:
        p, d, t = self.pose, self.decision, self.telemetry
        loc, guarded = self.frame.localized, self.frame.guarded
        fix = loc.last_fix if loc is not None else None
        # the fix as the supervisor took it (no fix once stale), else the newest one seen
        quality = guarded.inputs.gnss_quality if guarded is not None else None
        if quality is None and fix is not None:
            quality = fix.quality
        age = self.correction_age_s()
        corr = "-" if age is None or not math.isfinite(age) else f"{age:.1f} s"
        tracking = self.frame.tracking
        prog = tracking.progress if tracking is not None else None
        mission = (
            "pass -"
            if prog is None
            else f"pass {prog.pass_index + 1}/{prog.passes} {prog.done_m:5.1f} m done "
            f"{prog.left_m:5.1f} m left"
        )
        if p is None:
            pos = "pose -"
        else:
            rp = row_pose(self.rows, p)
            pos = (
                f"s,d {rp.s_m:6.2f},{rp.d_m:+5.2f} m "
                f"v {p.speed_mps:4.2f} m/s sigma {p.sigma_xy_m * 100:4.1f} cm"
            )
        near = "-" if not math.isfinite(t.nearest_obstacle_m) else f"{t.nearest_obstacle_m:.2f} m"
        why = f" ({d.text})" if d.reasons and d.state is not State.RUNNING else ""
        if d.degraded:
            why += f" degraded ({','.join(r.value for r in d.degraded)})"
        return (
            f"t {now:7.2f} {d.state.value}{why} {mission} {pos} "
            f"fix {fix_type(quality)} corrections {corr} "
            f"nearest {near} blade {'on' if t.blade_on else 'off'}"
        )

"""The composition root: configuration -> drivers + core + loop (ARCHITECTURE.md).

The only core-side module that imports drivers. Each tick (``Controller.tick``):
drain every driver without blocking; fusion; perception and planning per completed scan;
control; the safety gate; the CAN command. The same object runs on the vehicle
(``run_realtime``) and in lockstep simulation (the simulator calls ``loop.tick``).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drivers.canbus import open_bus
from drivers.gnss import GnssDriver
from drivers.imu import ImuDriver
from drivers.lidar import LidarReceiver
from drivers.motors import DriveSet
from drivers.odometry import SkidSteerOdometry
from mower_base.messages import GnssFix, ImuSample, Pose2D, Scan
from mower_base.scenario import World
from mower_ctl.config import Config, ConfigError
from mower_ctl.control import (
    MotionLimiter,
    ReferencePlanner,
    RowPose,
    approach_speed_mps,
    corridor_polygon,
    pure_pursuit_curvature,
)
from mower_ctl.fusion import PoseEkf
from mower_ctl.geo import LocalFrame, RowFrame
from mower_ctl.loop import Loop, Task
from mower_ctl.obstacles import ObstacleMemory
from mower_ctl.people import NOBODY, PeopleCheck, check_people
from mower_ctl.perception import RowGeometry, perceive, zone_count
from mower_ctl.safety import Decision, Inputs, IntrusionMonitor, State, Supervisor, gate
from mower_ctl.sdnotify import ServiceLink
from mower_ctl.visibility import scan_visibility

log = logging.getLogger(__name__)

LOOP_PERIOD_S = 0.02
STOPPED_SPEED_MPS = 0.02
FUSED_TRACK_MAX = 180_000  # one hour of fused poses at 50 Hz
RESET_WAIT_S = 2.0  # an operator's reset waits this long for the drives to clear their fault


@dataclass
class Devices:
    lidar: LidarReceiver
    gnss: GnssDriver
    imu: ImuDriver
    drives: DriveSet

    def close(self) -> None:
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
    g, i = cfg.gnss, cfg.imu
    # the poll's budget in the loop's own time: dilated with it under MOWER_TIME_SCALE (HIL
    # under emulation), and in lockstep simulation no wall clock at all (the cap bounds it)
    lidar = LidarReceiver(cfg.lidar, clock=clock, timer=clock, **(lidar_overrides or {}))
    gnss = GnssDriver(
        g.port,
        g.baud,
        require_checksum=g.require_checksum,
        must_exist=g.must_exist,
        stale_after_s=g.stale_after_s,
        gst_max_age_s=g.gst_max_age_s,
        port_file=g.port_file,
    )
    imu = ImuDriver(
        i.port,
        i.baud,
        must_exist=i.must_exist,
        stale_after_s=i.stale_after_s,
        port_file=i.port_file,
    )
    bus = open_bus(cfg.drives.can)
    drives = DriveSet.from_config(cfg.drives, bus, clock=clock, sleep=sleep)
    return Devices(lidar, gnss, imu, drives)


@dataclass(frozen=True, slots=True)
class Pass:
    start: tuple[float, float]  # row frame
    end: tuple[float, float]


def resolve_passes(passes, site: World, rows: RowFrame | None = None) -> tuple[Pass, ...]:
    """Row passes in the row frame; WGS84 ends go through the site's datum."""
    local = LocalFrame.from_world(site)
    rows = rows if rows is not None else RowFrame.from_world(site)

    def row_point(sd, wgs) -> tuple[float, float]:
        if sd is not None:
            return (float(sd[0]), float(sd[1]))
        e, n, _ = local.to_enu(wgs[0], wgs[1], site.datum.alt_m)
        return rows.to_row(e, n)

    return tuple(
        Pass(row_point(p.start, p.start_wgs84), row_point(p.end, p.end_wgs84)) for p in passes
    )


def drivable_passes(
    passes, site: World, rows: RowFrame | None = None, where: str = "mission.passes"
) -> tuple[Pass, ...]:
    """:func:`resolve_passes`, or ConfigError for a mission the controller cannot drive: the
    planner's window runs along +s, so a pass must end further along the row than it starts
    (such a pass met it with a window of negative length, and the loop died on it)."""
    out = resolve_passes(passes, site, rows)
    problems = [
        f"{where}[{i}]: must end further along the row (+s) than it starts "
        f"(got s = {p.start[0]:.2f} m to s = {p.end[0]:.2f} m)"
        for i, p in enumerate(out)
        if not p.end[0] > p.start[0]
    ]
    if not out:
        problems.append(f"{where}: must name at least one pass (got none)")
    if problems:
        raise ConfigError(problems)
    return out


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


class Controller:
    """Drivers, fusion, perception, planner, tracker and supervisor in one fixed-rate loop."""

    def __init__(
        self,
        cfg: Config,
        site: World,
        row_width_m: float,
        devices: Devices,
        service: ServiceLink | None = None,
    ):
        self.cfg = cfg
        self.service = service if service is not None else ServiceLink.from_env()
        self._tick_started_s: float | None = None
        self.dev = devices
        self.rows = RowFrame.from_world(site)
        self.row_width_m = row_width_m
        self.row_geometry = RowGeometry(
            site.row_origin_enu_m[0], site.row_origin_enu_m[1], site.row_bearing_deg, row_width_m
        )
        self.ekf = PoseEkf.from_config(cfg, site.datum)
        self.odometry = SkidSteerOdometry.from_config(cfg.drives)
        self.supervisor = Supervisor(cfg.safety, blade_enabled=cfg.mission.blade)
        self.intrusion = IntrusionMonitor(cfg.safety)
        self.memory = ObstacleMemory()
        params = cfg.planner[cfg.control.planner_set]
        self.planner = ReferencePlanner(cfg.control, params, row_width_m)
        self.limiter = MotionLimiter(cfg.control, cfg.drives.track_width_m)
        self.passes = drivable_passes(cfg.mission.passes, site, self.rows)
        self.telemetry = Telemetry()
        self.reference_sd: np.ndarray | None = None  # the last rollout, row frame
        self.obstacles_sd = np.zeros((0, 2))
        self.obstacle_radii = np.zeros(0)
        self.last_scan_s: float | None = None  # the newest scan that proved it sees
        self.last_blind_scan_s: float | None = None
        self.people: PeopleCheck = NOBODY
        self.last_imu_s: float | None = None
        self.last_fix: GnssFix | None = None  # the newest fix, used or not (status line)
        self.last_used_fix: GnssFix | None = None  # the newest fix the pose filter used
        self._pose_reset_seen_s: float | None = None
        self.last_pose_update_s: float | None = None
        self.pose: Pose2D | None = None
        self._pending_scan: Scan | None = None
        self._roll_pitch = (0.0, 0.0)
        self._faulted_handled = False
        self._reset_until_s: float | None = None
        self._prev_tick_s: float | None = None
        self.decision: Decision = self.supervisor.last
        self.loop = Loop(
            LOOP_PERIOD_S,
            [
                Task("sense", LOOP_PERIOD_S, 0.004, self._sense),
                Task("perceive", LOOP_PERIOD_S, 0.012, self._perceive),
                Task("control", LOOP_PERIOD_S, 0.003, self._control),
                # after the command is on the bus: a new scan's obstacles reach the field
                # one tick later, and a grid rebuild never delays a command
                Task("replan", cfg.control.replan_period_s, 0.03, self._replan),
            ],
            # our heartbeat between tasks, not only once a tick: one slow tick (a first grid
            # build under emulation) must not starve the drives' consumer timeout; a hung
            # task still does, and the drives stop by themselves
            after_each=devices.drives.keep_alive,
        )

    # ------------------------------------------------------------ start and stop

    def start(self, now_s: float, drive_timeout_s: float = 5.0) -> None:
        """Open the serial devices and bring up the drives (blocking, with timeouts)."""
        self.dev.gnss.start(now_s)
        self.dev.imu.start(now_s)
        self.dev.drives.start(drive_timeout_s)
        self.dev.lidar.flush()  # what queued meanwhile is stale: the loop starts fresh

    def begin_mission(self) -> None:
        self.supervisor.start()

    def reset_fault(self) -> bool:
        """The operator's explicit reset: clear the drives' faults, re-enable them, and leave
        FAULT if nothing faulty remains (the supervisor re-checks every input next tick)."""
        if self.supervisor.state is not State.FAULT:
            return False
        self.dev.drives.reset_fault()
        self.dev.drives.enable()
        self._reset_until_s = (self._prev_tick_s or 0.0) + RESET_WAIT_S
        log.warning("fault reset by the operator: waiting for the drives to clear it")
        return True

    def request_stop(self, reason: str) -> None:
        if self.supervisor.state is not State.STOPPING:
            self.service.stopping(f"STOPPING ({reason})")
        self.supervisor.request_stop(reason)

    def shutdown(self) -> None:
        """Drives disabled and the bus left quiet (after a controlled stop, or at once)."""
        self.dev.drives.command(0.0, 0.0)
        self.dev.drives.stop()

    # ------------------------------------------------------------ the tasks

    def _sense(self, now: float) -> None:
        self._tick_started_s = time.perf_counter()
        d = self.dev
        for scan in d.lidar.poll(now):
            self._pending_scan = scan  # the newest completed revolution
            self.telemetry.scans += 1
        fused = False
        for msg in d.gnss.poll(now):
            used = self.ekf.handle(msg)
            if isinstance(msg, GnssFix):
                self.last_fix = msg
                if used:  # a fix the gate refuses is no better than none for safety
                    self.last_used_fix = msg
            fused = True
        if self.ekf.last_reset_s != self._pose_reset_seen_s:
            self._follow_pose_reset()
        for sample in d.imu.poll(now):
            self.last_imu_s = sample.stamp_s
            if isinstance(sample, ImuSample) and math.isfinite(sample.rpy_rad[0]):
                self._roll_pitch = (sample.rpy_rad[0], sample.rpy_rad[1])
            self.ekf.handle(sample)
            fused = True
        odo = self.odometry.update(d.drives.poll(now))
        if odo is not None:
            self.ekf.handle(odo)
            fused = True
        if fused:  # the fused pose is as fresh as its newest measurement
            self.last_pose_update_s = now
        self.pose = self.ekf.pose(now)
        self.telemetry.fused_xy.append((self.pose.x_m, self.pose.y_m))

    def _follow_pose_reset(self) -> None:
        """The filter re-initialized its position from GNSS (fusion.py): what was mapped with
        the old position (obstacle memory, the intrusion monitor's view) jumps with it."""
        self._pose_reset_seen_s = self.ekf.last_reset_s
        dx, dy = self.ekf.last_reset_shift_m
        s0, d0 = self.rows.to_row(0.0, 0.0)
        s1, d1 = self.rows.to_row(dx, dy)
        self.memory.shift(s1 - s0, d1 - d0)
        self.obstacles_sd, self.obstacle_radii = self.memory.arrays()
        self.intrusion.shift(dx, dy)
        log.warning(
            "pose re-initialized from GNSS after %.1f s of rejected fixes: moved %.2f m",
            self.cfg.fusion.gnss_reset_after_s,
            math.hypot(dx, dy),
        )

    def _perceive(self, now: float) -> None:
        """A scan that proves it sees (its lower rings' returns, then the ground fit)
        refreshes the LiDAR for the supervisor; one that does not counts as no scan."""
        scan, self._pending_scan = self._pending_scan, None
        if scan is None:
            return
        lidar = self.cfg.lidar
        if self.dev.lidar.flooded:  # late data from a backlog: no scan ('lidar_flooded')
            return
        vis = scan_visibility(scan, lidar.mount, lidar.min_range_m, self.cfg.perception)
        if not vis.sees:
            self._blind(scan, vis.reason)
            return
        if self.pose is None or not math.isfinite(self.pose.sigma_xy_m):
            self._sees(scan)  # perception waits for a pose
            return
        res = perceive(
            scan.points,
            self.pose,
            lidar.mount,
            self.cfg.perception,
            self.row_geometry,
            roll_rad=self._roll_pitch[0],
            pitch_rad=self._roll_pitch[1],
            scan_stamp_s=scan.stamp_s,
        )
        if res.ground.fallback:
            self._blind(scan, f"no ground plane ({res.ground.seeds} ground seeds)")
            return
        self._sees(scan)
        path = self._planned_path_vehicle()
        self.supervisor.zones(
            zone_count(res, self._zone(self.cfg.safety.stop_zone, path)),
            zone_count(res, self._zone(self.cfg.safety.slow_zone, path)),
        )
        world = [(o.x_m, o.y_m) for o in res.obstacles]
        self.intrusion.update(world, self._to_vehicle(world))
        if res.obstacles:
            sd = self.rows.to_row_array(np.array(world))
            radii = np.array([o.radius_m for o in res.obstacles])
        else:
            sd, radii = np.zeros((0, 2)), np.zeros(0)
        persons = np.array([o.could_be_person for o in res.obstacles], dtype=bool)
        self.memory.update(sd, radii, now, persons)
        self.obstacles_sd, self.obstacle_radii = self.memory.arrays()
        self.telemetry.obstacles = len(res.obstacles)

    def _sees(self, scan: Scan) -> None:
        if self.telemetry.blind_reason:
            log.warning("LiDAR sees again after %d blind scans", self.telemetry.blind_scans)
            self.telemetry.blind_reason = ""
        gap = self.last_scan_s is None or scan.stamp_s - self.last_scan_s > (
            self.cfg.safety.lidar_timeout_s
        )
        if gap:  # what reappears after a gap did not walk in: start again as at the start
            self.intrusion.forget()
        self.last_scan_s = scan.stamp_s

    def _blind(self, scan: Scan, reason: str) -> None:
        if not self.telemetry.blind_reason:
            log.warning("LiDAR scan cannot see: %s", reason)
        self.last_blind_scan_s = scan.stamp_s
        self.telemetry.blind_scans += 1
        self.telemetry.blind_reason = reason

    def _reference_vehicle(self) -> np.ndarray | None:
        """The last rollout in the vehicle frame, from the vehicle itself; None without one."""
        ref = self.reference_sd
        if ref is None or len(ref) < 2 or self.pose is None:
            return None
        return np.vstack([[0.0, 0.0], self._to_vehicle_array(self.rows.to_enu_array(ref))])

    def _planned_path_vehicle(self) -> np.ndarray | None:
        """The path of the safety zones: the rollout while RUNNING, else None (the zones then
        lie straight ahead)."""
        return self._reference_vehicle() if self.decision.state is State.RUNNING else None

    @staticmethod
    def _zone(z, path_vehicle: np.ndarray | None) -> np.ndarray:
        """A safety zone (vehicle frame): the band the vehicle will sweep along its planned
        path from ``x_min_m`` to ``x_max_m`` ahead; straight ahead when there is no plan."""
        if path_vehicle is None:
            return np.array(z.polygon())
        return corridor_polygon(path_vehicle, z.x_min_m, z.x_max_m, z.half_width_m)

    def _to_vehicle_array(self, xy: np.ndarray) -> np.ndarray:
        """ENU points (N, 2) -> the vehicle frame of the fused pose."""
        p = self.pose
        assert p is not None
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        dx, dy = xy[:, 0] - p.x_m, xy[:, 1] - p.y_m
        return np.column_stack([c * dx + s * dy, -s * dx + c * dy])

    def _to_vehicle(self, world: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if not world:
            return []
        return [tuple(v) for v in self._to_vehicle_array(np.array(world)).tolist()]

    def _replan(self, now: float) -> None:
        if self.pose is None or self.telemetry.mission_done:
            return
        s, _ = self.rows.to_row(self.pose.x_m, self.pose.y_m)
        goal = self.passes[self.telemetry.pass_index].end
        if s >= goal[0]:  # past the pass's end (control ends it when running): no window
            return
        lane = (
            np.abs(self.obstacles_sd[:, 1]) < self.row_width_m / 2.0
            if len(self.obstacles_sd)
            else np.zeros(0, dtype=bool)
        )
        # people are planned around with the clearance the robot must keep from them
        radii = self.obstacle_radii + np.where(
            self._persons(now), self.cfg.safety.person_clearance_m, 0.0
        )
        self.planner.update(goal, self.obstacles_sd[lane], radii[lane], s, now)

    def _persons(self, now: float) -> np.ndarray:
        """Which of ``obstacles_sd`` could be a person and are there (seen recently); the
        memory's order is that of its last ``arrays()``: it only changes in perceive and a
        pose reset, and both refresh the arrays at once."""
        return self.memory.persons(now, self.cfg.safety.person_memory_s)

    def _row_pose(self) -> RowPose:
        p = self.pose
        assert p is not None
        s, d = self.rows.to_row(p.x_m, p.y_m)
        return RowPose(s, d, self.rows.yaw_to_row(p.yaw_rad))

    def _control(self, now: float) -> None:
        dt = LOOP_PERIOD_S if self._prev_tick_s is None else max(now - self._prev_tick_s, 1e-3)
        self._prev_tick_s = now
        left = right = 0.0
        decision = self.supervisor.last
        running = decision.state is State.RUNNING
        if (
            self.pose is not None
            and self.planner.field is not None
            and not self.telemetry.mission_done
        ):
            # the rollout also while not running: the supervisor judges the path that the
            # robot would take (a person beside it stops the robot only if the path is near)
            rp = self._row_pose()
            goal = self.passes[self.telemetry.pass_index].end
            to_goal = math.hypot(goal[0] - rp.s_m, goal[1] - rp.d_m)
            if running and (to_goal <= self.cfg.control.goal_tolerance_m or rp.s_m >= goal[0]):
                self._next_pass(now)
            else:
                ref = self.planner.reference(rp)
                self.reference_sd = ref
                if running:
                    k = pure_pursuit_curvature(ref, rp, self.cfg.control.pursuit_m)
                    v_want = min(
                        self.cfg.control.cruise_mps * decision.speed_scale,
                        approach_speed_mps(self.cfg.control, to_goal),
                    )
                    m = self.limiter.step(v_want, k, dt)
                    left, right = self.limiter.wheels(m)
        if not running:
            self.limiter.reset()
        self._gate_and_send(now, left, right)

    def _next_pass(self, now: float) -> None:
        t = self.telemetry
        if t.pass_index + 1 < len(self.passes):
            t.pass_index += 1
            self._replan(now)
            log.info("row pass %d of %d", t.pass_index + 1, len(self.passes))
        else:
            t.mission_done = True
            self.request_stop("mission_complete")

    def _inputs(self, now: float) -> Inputs:
        h = self.dev.drives.health(now)
        nodes = getattr(h, "nodes", ())
        faults = tuple(
            f"drive node {n.node_id}: "
            + ("fault" if n.fault else n.dropout_reason)
            + (f" ({n.last_emcy_name})" if n.last_emcy_name else "")
            for n in nodes
            if n.fault or n.dropped_out  # a drive that stopped by itself is not running
        )
        hb_age = max((n.heartbeat_age_s for n in nodes), default=math.inf)
        if any(n.heartbeat_lost for n in nodes):
            hb_age = math.inf
        fix = self.last_used_fix
        fresh_fix = fix is not None and now - fix.stamp_s <= self.cfg.gnss.stale_after_s
        pose = self.pose
        self.people = self._check_people(now)
        return Inputs(
            now_s=now,
            lidar_last_s=self.last_scan_s,
            imu_last_s=self.last_imu_s,
            pose_last_s=self.last_pose_update_s,
            gnss_quality=fix.quality if fresh_fix else 0,
            gnss_last_used_s=fix.stamp_s if fix is not None else None,
            pose_reset_s=self.ekf.last_reset_s,
            pose_sigma_xy_m=pose.sigma_xy_m if pose is not None else math.inf,
            drives_enabled=self.dev.drives.started,
            drive_heartbeat_age_s=hb_age,
            drive_faults=faults,
            intrusion=self.intrusion.active,
            lidar_blind_last_s=self.last_blind_scan_s,
            lidar_flooded=self.dev.lidar.flooded,
            person_ahead=self.people.ahead,
            person_near_blade=self.people.near_blade,
        )

    def _check_people(self, now: float) -> PeopleCheck:
        """People of the obstacle memory against the path the robot would take now."""
        if self.pose is None or not len(self.obstacles_sd):
            return NOBODY
        persons = self._persons(now)
        if not persons.any():
            return NOBODY
        xy = self._to_vehicle_array(self.rows.to_enu_array(self.obstacles_sd[persons]))
        return check_people(
            xy,
            self.obstacle_radii[persons],
            self._reference_vehicle(),
            self.cfg.safety,
            self.cfg.control.half_width_m,
        )

    def _gate_and_send(self, now: float, left: float, right: float) -> None:
        sup = self.supervisor
        inputs = self._inputs(now)
        if self._reset_until_s is not None:  # an operator's reset, once the drives agree
            if not inputs.drive_faults and inputs.drive_heartbeat_age_s < math.inf:
                sup.reset()
                self._reset_until_s = None
            elif now > self._reset_until_s:
                log.error("fault reset refused: %s", ", ".join(inputs.drive_faults) or "heartbeat")
                self._reset_until_s = None
        self.decision = d = sup.update(inputs)
        g = gate(left, right, d, self.cfg.control.max_wheel_mps)
        drives = self.dev.drives
        if d.state is State.FAULT:
            if not self._faulted_handled:
                drives.quick_stop()
                self._faulted_handled = True
        else:
            self._faulted_handled = False
            if drives.started:
                blade = self.cfg.drives.blade
                drives.command(
                    g.left_mps,
                    g.right_mps,
                    blade.rpm if (g.blade_on and blade is not None) else 0.0,
                )
        if (
            d.state is State.STOPPING
            and self.pose is not None
            and abs(self.pose.speed_mps) < STOPPED_SPEED_MPS
        ):
            self.shutdown()
            sup.finished_stopping()
        drives.tick(now)
        self._notify(now, d)
        self.telemetry.last_command = (g.left_mps, g.right_mps)
        self.telemetry.blade_on = g.blade_on
        if self.pose is not None and len(self.obstacles_sd):
            rp = self._row_pose()
            dist = np.hypot(self.obstacles_sd[:, 0] - rp.s_m, self.obstacles_sd[:, 1] - rp.d_m)
            self.telemetry.nearest_obstacle_m = float(dist.min() - self.obstacle_radii.min())
        else:
            self.telemetry.nearest_obstacle_m = math.inf

    def _notify(self, now: float, d: Decision) -> None:
        """systemd: READY once the drives are enabled and every sensor is fresh; WATCHDOG
        only from a tick that kept its period (a stalled loop stops feeding); STATUS."""
        busy = time.perf_counter() - (self._tick_started_s or time.perf_counter())
        stale = any(
            r.endswith("_stale")
            or r in ("lidar_blind", "lidar_flooded", "gnss_lost", "pose_uncertain")
            for r in d.reasons
        )
        self.service.tick(
            now,
            healthy=busy < LOOP_PERIOD_S,
            drives_enabled=self.dev.drives.started,
            sensors_fresh=not stale and d.state is not State.INIT,
            status=d.state.value + (f" ({','.join(d.reasons)})" if d.reasons else ""),
        )

    # ------------------------------------------------------------ status

    def status_line(self, now: float) -> str:
        p, d, t = self.pose, self.decision, self.telemetry
        fix = self.last_fix
        q = fix.quality if fix is not None else 0
        pos = (
            "pose -"
            if p is None
            else (
                f"s,d {self._row_pose().s_m:6.2f},{self._row_pose().d_m:+5.2f} m "
                f"v {p.speed_mps:4.2f} m/s sigma {p.sigma_xy_m * 100:4.1f} cm"
            )
        )
        near = "-" if not math.isfinite(t.nearest_obstacle_m) else f"{t.nearest_obstacle_m:.2f} m"
        why = f" ({','.join(d.reasons)})" if d.reasons and d.state is not State.RUNNING else ""
        return (
            f"t {now:7.2f} {d.state.value}{why} {pos} gga {q} nearest {near} "
            f"blade {'on' if t.blade_on else 'off'}"
        )

"""``mower-ctl --sim``: the full controller against the simulated orchard of a scenario.

Nothing is mocked: the controller's real drivers open a UDP socket on loopback, the ptys of
the simulated GNSS and IMU, and a python-can virtual bus to the drive emulators. In
lockstep the simulator writes the bytes of each 20 ms step, then the loop ticks at the new
simulated time: deterministic and faster than real time. ``--realtime`` paces the same
steps on the wall clock (SIGTERM/SIGINT then end in a controlled stop).

A simulation starts its mission by itself and ends when it completes. With ``wait_start`` it
behaves as the vehicle: IDLE until a start, a completed mission back to IDLE; commands come
from ``commands`` (``--command-at WORD@T``, sim times) or an operator link, and a run with
scheduled commands only ends once all were given and the robot has stood IDLE for a second.

RTK corrections come over real TCP: by default from a simulated NTRIP caster on 127.0.0.1
(sim_hw/ntrip_caster.py), one epoch of RTCM 3 frames each simulated second; with ``ntrip_url``
(``--ntrip``) from that caster instead, and the simulated receiver takes whatever it sends.
The controller's NTRIP client runs in its thread as on the vehicle; in lockstep the runner
waits (at most ``CORRECTIONS_WAIT_S`` of wall time) until the client has received an epoch
the simulated caster sent before the tick that should see it, so a run stays deterministic.
``caster_events`` (tests): at sim times, ``stop``, ``restart``, ``silent``, ``resume``,
``garbage`` or ``clean`` the simulated caster.

The controller runs on its configuration (what it believes: config/sim.yaml by default), the
simulated robot is the rig's (what it is: sim_hw/rig.py, config/sim-rig.yaml by default, the
nominal robot with the blade drive config/sim.yaml expects). Both ends of the drives' bus are
on a virtual channel of the runner's own, whatever the rig's ``drives.can`` says.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from drivers.ntrip_config import parse_caster_url
from drivers.ntrip_config import read_password as read_ntrip_password
from mower_base import cmdline
from mower_base.clock import MonotonicClock, SimClock
from mower_ctl.app import LOOP_PERIOD_S, Controller, attach_operator, open_devices, with_operator
from mower_ctl.commands import Command, CommandRequest
from mower_ctl.config import CONFIG_DIR, Config, Scenario, load_config, load_scenario
from mower_ctl.config.control import RowPass
from mower_ctl.config.operator import read_password
from mower_ctl.control import inflate, planner_lane_width_m
from mower_ctl.navigate import drivable_passes
from mower_ctl.planning.apf import plan
from mower_ctl.planning.evaluation import polyline_distances_m
from mower_ctl.safety import State
from sim_hw.canopy import canopy_of
from sim_hw.columns import Columns
from sim_hw.ntrip_caster import SimCaster
from sim_hw.orchard import Fault, SimOrchard
from sim_hw.rig import Rig, RigCan, load_rig

log = logging.getLogger(__name__)
DEFAULT_SCENARIO = CONFIG_DIR / "scenarios" / "paper_field_1.yaml"
DEFAULT_CONFIG = CONFIG_DIR / "sim.yaml"
DEFAULT_RIG = CONFIG_DIR / "sim-rig.yaml"
READY_TIMEOUT_S = 10.0
CORRECTIONS_WAIT_S = 0.5  # wall seconds the lockstep runner waits for an epoch to arrive
SIM_NTRIP_USER = "mower"
CASTER_EVENTS = ("stop", "restart", "silent", "resume", "garbage", "clean")
_channel_ids = itertools.count()


def sim_config(cfg: Config, sc: Scenario, device_file: Path) -> Config:
    """The controller configuration for a scenario: its lane, its row pass, sim devices."""
    r = dataclasses.replace
    return r(
        cfg,
        gnss=r(cfg.gnss, port_file=str(device_file), must_exist=True),
        imu=r(cfg.imu, port_file=str(device_file), must_exist=True),
        mission=r(
            cfg.mission, passes=(RowPass(start=sc.start, end=sc.goal),), row_width_m=sc.row.width_m
        ),
        drives=r(
            cfg.drives,
            can=r(cfg.drives.can, channel=f"mower-sim-{os.getpid()}-{next(_channel_ids)}"),
        ),
    )


def on_bus(rig: Rig, cfg: Config) -> Rig:
    """The rig with its drives on the controller's bus (the runner's own virtual channel)."""
    c = cfg.drives.can
    drives = dataclasses.replace(rig.drives, can=RigCan(c.interface, c.channel, c.bitrate))
    return dataclasses.replace(rig, drives=drives)


def reference_plan(cfg: Config, sc: Scenario) -> np.ndarray:
    """The planner's offline plan for the scenario, as the controller sees the lane: the same
    method and parameters, obstacles inflated as the controller inflates them, rows moved in by
    the half width, and a long lane planned in windows of the controller's horizon."""
    c = cfg.control
    obs = np.array([o.at for o in sc.obstacles], float).reshape(-1, 2)
    radii = np.array([o.radius_m for o in sc.obstacles], float)
    res = plan(
        c.method,
        cfg.planner[c.planner_set],
        planner_lane_width_m(sc.row.width_m, c.half_width_m),
        sc.start,
        sc.goal,
        obs,
        inflate(radii, c.obstacle_inflation_m),
        window_m=c.horizon_m,
    )
    return res.path


def max_deviation_m(path: np.ndarray, reference: np.ndarray) -> float:
    """Largest distance from a true path point to the reference polyline."""
    if len(path) == 0 or len(reference) < 2:
        return math.nan
    return float(polyline_distances_m(path, reference).max())


class Trace(Columns):
    """Per tick: t, state, blade commanded, true speed, true blade rpm (26 bytes a row);
    iterated as tuples ``(t_s, state value, blade_on, speed_mps, blade_rpm)``."""

    STATES = tuple(st.value for st in State)
    _CODES = {v: i for i, v in enumerate(STATES)}

    def __init__(self) -> None:
        super().__init__(
            [
                ("t_s", "f8"),
                ("state", "u1"),
                ("blade_on", "?"),
                ("speed_mps", "f8"),
                ("blade_rpm", "f8"),
            ]
        )

    def append(self, t_s: float, state: str, blade_on: bool, speed: float, rpm: float) -> None:
        super().append(t_s, self._CODES[state], blade_on, speed, rpm)

    def __iter__(self) -> Iterator[tuple]:
        states = self.STATES
        for t, code, blade, speed, rpm in super().__iter__():
            yield t, states[code], blade, speed, rpm


class SimRun:
    """One simulated run: orchard, devices, controller; ``run()`` returns the summary."""

    def __init__(
        self,
        scenario: Scenario,
        cfg: Config,
        *,
        faults: tuple[Fault, ...] = (),
        realtime: bool = False,
        speedup: float | None = None,
        duration_s: float | None = None,
        status: Callable[[str], None] | None = None,
        workdir: Path | None = None,
        seed: int = 0,
        resets_s: tuple[float, ...] = (),
        rig: Rig | None = None,
        wait_start: bool = False,
        commands: tuple[tuple[float, str], ...] = (),
        ntrip_url: str | None = None,
        caster_events: tuple[tuple[float, str], ...] = (),
        record: Path | None = None,
        world=None,
        navigator: Callable[[Config], object] | None = None,
    ):
        """``world`` (sim_hw.orchard.OrchardWorld) and ``navigator`` (the controller's
        configuration -> a navigator): a whole block's (mower_ctl/mission_sim.py)."""
        # operators' commands at sim times (a fault reset is one: --reset-at)
        schedule = [(float(t), Command(w)) for t, w in commands]
        schedule += [(float(t), Command.RESET) for t in resets_s]
        self.schedule = sorted(schedule, key=lambda c: c[0])
        # with wait_start and only scheduled commands (no operator link) the run ends once
        # they were all given and the robot stands IDLE
        self.scheduled_only = bool(self.schedule)
        self._ids = itertools.count(1)
        self.link = None  # the operator link, when the configuration names a broker
        self.wait_start = wait_start
        self.results: list = []  # every command's result, in order
        self.sc = scenario
        self.faults = faults
        self.realtime = realtime
        self.speedup = speedup
        self.status = status
        self.tmp = workdir or Path(tempfile.mkdtemp(prefix="mower-sim-"))
        device_file = self.tmp / "devices.json"
        # the corrections: the simulated caster (its password in a file, as on the vehicle)
        # or an outside one (its password from the configuration's file or the environment)
        self.caster: SimCaster | None = None
        if ntrip_url is None:
            w = scenario.world.datum
            secret = f"sim-{os.getpid()}"
            self.caster = SimCaster(
                users={SIM_NTRIP_USER: secret}, datum=(w.lat_deg, w.lon_deg, w.alt_m), seed=seed
            )
            pw = self.tmp / "ntrip-password"
            pw.write_text(secret + "\n", encoding="utf-8")
            pw.chmod(0o600)
            cfg = dataclasses.replace(
                cfg,
                ntrip=dataclasses.replace(
                    cfg.ntrip, url=self.caster.url(SIM_NTRIP_USER), password_file=str(pw)
                ),
            )
        else:
            cfg = dataclasses.replace(cfg, ntrip=dataclasses.replace(cfg.ntrip, url=ntrip_url))
        for _t, what in caster_events:
            if what not in CASTER_EVENTS:
                raise ValueError(f"caster event {what!r}: one of {', '.join(CASTER_EVENTS)}")
        self.caster_events = sorted(caster_events)
        self.cfg = sim_config(cfg, scenario, device_file)
        # a pass the controller can drive, before any device opens (ConfigError)
        where = f"{scenario.name}: start, goal"
        drivable_passes(self.cfg.mission.passes, scenario.world, where=where)
        self.clock = SimClock()
        self.wall = MonotonicClock()
        length = math.dist(scenario.start, scenario.goal)
        self.duration_s = duration_s or 60.0 + 4.0 * length / self.cfg.control.cruise_mps
        # sim_hw's emitter sends from an ephemeral port of 127.0.0.1: any source port
        lidar_over = {
            "bind_address": "127.0.0.1",
            "bind_port": 0,
            "source_address": "127.0.0.1",
            "source_port": None,
        }
        # the simulated robot; a bad rig file fails here, before any device opens
        self.rig = on_bus(rig if rig is not None else load_rig(DEFAULT_RIG), self.cfg)
        self.devices = open_devices(
            self.cfg, self.clock.now, sleep=self._advance, lidar_overrides=lidar_over
        )
        self.orchard = SimOrchard(
            scenario,
            self.rig,
            lidar_target=self.devices.lidar.address,
            device_file=device_file,
            faults=faults,
            seed=seed,
            corrections=True,
            world=world,
        )
        self.ctl = Controller(
            self.cfg,
            scenario.world,
            scenario.row.width_m,
            self.devices,
            autostart=not wait_start,
            navigator=navigator(self.cfg) if navigator is not None else None,
        )
        self.ctl.add_frame_sink("results", lambda f: self.results.extend(f.results))
        self.record_path = record  # --record FILE: the black box (from the drives' start)
        self.recorder = None
        self.record_stats = None
        self._stop_signal: str | None = None
        self.stop_signal: str | None = None  # the signal that asked for a stop, if one did
        self._wall_t0 = 0.0
        self.trace = Trace()

    # ------------------------------------------------------------ time

    def _advance(self, dt_s: float) -> None:
        """Move the world by dt (writing its bytes), then the clock; paced when asked."""
        t0 = self.clock.now()
        self.orchard.step(t0, t0 + dt_s)
        if self.caster is not None:
            while self.caster_events and self.caster_events[0][0] <= t0 + dt_s:
                self._caster_event(self.caster_events.pop(0)[1])
            epochs = self.caster.epochs
            self.caster.step(t0, t0 + dt_s)
            if self.caster.epochs > epochs:
                self._wait_corrections()
        self.clock.advance(dt_s)
        rate = 1.0 if self.realtime else self.speedup
        if rate:
            self.wall.sleep_until(self._wall_t0 + self.clock.now() / rate)

    def _caster_event(self, what: str) -> None:
        c = self.caster
        log.info("simulated caster: %s at t = %.2f s", what, self.clock.now())
        if what == "stop":
            c.stop()
        elif what == "restart":
            c.restart()
        else:
            c.silent = what == "silent"
            c.garbage = what == "garbage"

    def _wait_corrections(self) -> None:
        """Lockstep: until the client has what the simulated caster sent (bounded)."""
        client, c = self.devices.ntrip, self.caster
        if self.realtime or client is None or c.silent or c.garbage or not c.streaming_clients:
            return
        want = sum(c.frames_sent.values())
        end = time.monotonic() + CORRECTIONS_WAIT_S
        while client.counters["frames"] + self._frames_lost < want and time.monotonic() < end:
            time.sleep(0.0005)
        self._frames_lost = want - client.counters["frames"]  # sent while it was away

    _frames_lost = 0

    def _on_signal(self, signum: int, _frame: object) -> None:
        self._stop_signal = self.stop_signal = signal.Signals(signum).name.lower()

    # ------------------------------------------------------------ the run

    def run(self) -> dict:
        self._wall_t0 = self.wall.now()
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            return self._run()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self.close()

    def _run(self) -> dict:
        ctl, dt = self.ctl, LOOP_PERIOD_S
        if self.record_path is not None:
            from mower_ctl.recording.session import start_recording

            self.recorder = start_recording(
                ctl, self.record_path, self.sc.world, self.clock.now, mode="sim"
            )
        ctl.start(self.clock.now())
        if self.caster is not None:  # the first epoch (t = 0) once the client streams
            end = time.monotonic() + READY_TIMEOUT_S
            while not self.caster.streaming_clients and time.monotonic() < end:
                time.sleep(0.001)
            self.caster.send_epoch(0.0)
            self._wait_corrections()
        self.link = attach_operator(ctl, self.sc.world, self.clock.now)
        if self.link is not None:
            self.scheduled_only = False  # commands may come at any time: run to the end
        ready_by = self.clock.now() + READY_TIMEOUT_S
        while ctl.decision.state is State.INIT and self.clock.now() < ready_by:
            self._advance(dt)
            ctl.loop.tick(self.clock.now())
        last_status = -math.inf
        end = self.duration_s
        idle_since: float | None = None
        while self.clock.now() < end:
            if self._stop_signal:
                from mower_ctl.recording.session import supervisor_input

                supervisor_input(
                    self.recorder, ctl, self.clock.now(), "request_stop", self._stop_signal
                )
                self._stop_signal = None
                end = min(end, self.clock.now() + 10.0)
            self._advance(dt)
            now = self.clock.now()
            while self.schedule and now >= self.schedule[0][0]:
                _, cmd = self.schedule.pop(0)
                ctl.inbox.offer(CommandRequest(cmd, f"sim-{next(self._ids)}", "schedule", now))
            ctl.loop.tick(now)
            self.trace.append(
                now,
                ctl.decision.state.value,
                ctl.telemetry.blade_on,
                self.orchard.vehicle.speed_mps,
                self.orchard.drives.blade_rpm(),
            )
            wall = self.wall.now()
            if self.status and wall - last_status >= 0.5:
                last_status = wall
                self.status(ctl.status_line(now))
            state = ctl.decision.state
            pending = bool(self.schedule)
            if state is State.STOPPED or (
                state is State.FAULT and not pending and self._fault_settled(now)
            ):
                break
            if state is State.IDLE and not pending:
                idle_since = now if idle_since is None else idle_since
            else:
                idle_since = None
            done = idle_since is not None and now - idle_since >= 1.0
            if self.wait_start and self.scheduled_only and done:
                break
        if ctl.decision.state not in (State.STOPPED,):
            ctl.shutdown()
        return self.summary()

    def _fault_settled(self, now: float) -> bool:
        """A fault ends the run once the vehicle has stood still for a second."""
        v = self.orchard.vehicle
        if abs(v.speed_mps) > 0.01:
            self._still_since = None
            return False
        if getattr(self, "_still_since", None) is None:
            self._still_since = now
        return now - self._still_since >= 1.0

    # ------------------------------------------------------------ results

    def summary(self) -> dict:
        tr, sc, ctl = self.orchard.truth, self.sc, self.ctl
        path = tr.sd
        ref = reference_plan(self.cfg, sc)
        final = path[-1]
        reached = math.dist(final, sc.goal) <= self.cfg.control.goal_tolerance_m + 0.1
        collided = bool(tr.collisions)
        success = reached and not collided and tr.row_crossings == 0
        state = ctl.decision.state
        if success:
            reason = "success"
        elif collided:
            reason = "collision"
        elif tr.row_crossings:
            reason = "row_crossing"
        elif state is State.FAULT:
            reason = "fault: " + ctl.decision.text
        elif state in (State.STOPPING, State.STOPPED) and not reached:
            reason = "stopped: " + ctl.decision.text
        else:
            reason = "goal_not_reached"
        return {
            "scenario": sc.name,
            "success": success,
            "reason": reason,
            "collisions": tr.collisions,
            "row_crossings": tr.row_crossings,
            "path_length_m": tr.path_length_m,
            "reference_length_m": float(np.hypot(*np.diff(ref, axis=0).T).sum()),
            "max_deviation_m": max_deviation_m(path, ref),
            "min_clearance_m": tr.min_clearance_m if math.isfinite(tr.min_clearance_m) else None,
            "min_person_clearance_m": (
                tr.min_person_clearance_m if math.isfinite(tr.min_person_clearance_m) else None
            ),
            "blind_scans": ctl.telemetry.blind_scans,
            "sim_time_s": self.clock.now(),
            "wall_time_s": self.wall.now() - self._wall_t0,
            "omega_max_deg_s": math.degrees(tr.max_yaw_rate_radps),
            "final_state": state.value,
            "stop_signal": self.stop_signal,
            "final_sd_m": [float(final[0]), float(final[1])],
            "faults": [f"{f.kind}@{f.t_s:g}" for f in self.faults],
            "stops": [{"t_s": round(s.t_s, 3), "reason": s.reason} for s in ctl.supervisor.stops],
            "drive_faults": [
                {"t_s": round(s.t_s, 3), "reason": s.reason} for s in ctl.supervisor.faults
            ],
            "loop": ctl.loop.summary(),
            "drive_states": {
                str(e.node_id): {"cia402": e.state.name, "nmt": e.nmt.name}
                for e in self.orchard.drives.nodes()
            },
            "planner_builds": ctl.planner.builds,
            "rtcm_frames": {str(k): n for k, n in sorted(ctl.dev.gnss.rtcm.stats.frames.items())},
            "correction_age_max_s": _rounded(ctl.telemetry.correction_age_max_s, 3),
            "fix_time_s": {
                m: round(s, 2) for m, s in sorted(self.orchard.gnss.time_by_mode_s.items())
            },
            "fix_changes": [
                {"t_s": round(t, 3), "mode": m} for t, m in self.orchard.gnss.mode_changes
            ],
            "degraded": [
                {"t_s": round(d["t_s"], 3), "end_s": _rounded(d["end_s"], 3), "reason": d["reason"]}
                for d in ctl.supervisor.degradations
            ],
            "ntrip": None if ctl.dev.ntrip is None else ctl.dev.ntrip.health().counters,
            "odo_scale": ctl.ekf.odo_scale,
            "_reference": ref,
            "_true_sd": path,
            "_fused_sd": ctl.rows.to_row_array(np.array(ctl.telemetry.fused_xy).reshape(-1, 2)),
            "_truth": tr,
        }

    def close(self) -> None:
        if self.recorder is not None:
            from mower_ctl.recording.session import stop_recording

            self.record_stats = stop_recording(self.recorder, self.ctl)
            self.recorder = None
        if self.link is not None:
            self.link.close()
        self.orchard.close()
        self.devices.close()
        if self.caster is not None:
            self.caster.close()


def _rounded(x: float | None, digits: int) -> float | None:
    return None if x is None else round(x, digits)


def public(summary: dict) -> dict:
    """The JSON-able part of a summary (keys without a leading underscore)."""
    return {k: v for k, v in summary.items() if not k.startswith("_")}


def exit_code(summary: dict) -> int:
    """0 when the run succeeded (goal reached, no collision, no row crossing, no fault left
    latched) or an operator's SIGTERM/SIGINT ended it in a controlled stop (STOPPED, without
    a collision or a row crossing); else 1: a collision, a row crossing, a fault still
    latched, or the goal not reached when the duration ran out."""
    if summary["final_state"] == State.FAULT.value:
        return cmdline.EXIT_RUN_FAILED
    if summary["success"]:
        return cmdline.EXIT_OK
    clean = not summary["collisions"] and not summary["row_crossings"]
    stopped = summary["stop_signal"] is not None and summary["final_state"] == "STOPPED"
    return cmdline.EXIT_OK if clean and stopped else cmdline.EXIT_RUN_FAILED


def check_record_path(path: str | None) -> None:
    """``--record FILE``: a file it cannot write is bad usage (ValueError), found before any
    device opens."""
    if not path:
        return
    try:
        Path(path).open("wb").close()
    except OSError as exc:
        raise ValueError(f"--record {path}: {exc.strerror}") from None


def run_cli(args) -> int:
    """``mower-ctl --sim ...``: load, validate (before any device opens), run, report; the
    exit code is :func:`exit_code` of the summary (2 for a bad file or --fault)."""
    from mower_ctl.config import ConfigError

    try:
        sc = load_scenario(args.scenario or DEFAULT_SCENARIO)
        canopy_of(sc)  # the simulated canopy's section: a bad one is exit 2 now
        cfg = with_operator(load_config(args.config or DEFAULT_CONFIG), args.broker, args.robot_id)
        if cfg.operator.broker_url:
            read_password(cfg.operator.password_file)  # a file it cannot read: exit 2 now
        rig = load_rig(args.rig or DEFAULT_RIG)
        faults = tuple(Fault.parse(f) for f in (args.fault or ()))
        if args.ntrip is not None:
            try:
                parse_caster_url(args.ntrip)
                read_ntrip_password(cfg.ntrip.password_file)
            except ValueError as exc:
                raise ValueError(f"--ntrip: {exc}") from None
            except OSError as exc:
                raise ValueError(f"--ntrip: ntrip.password_file: {exc}") from None
        check_record_path(args.record)
        passes = sim_config(cfg, sc, Path(os.devnull)).mission.passes
        drivable_passes(passes, sc.world, where=f"{args.scenario or DEFAULT_SCENARIO}: start, goal")
    except (ConfigError, ValueError) as exc:
        print(f"mower-ctl: {exc}", file=sys.stderr, flush=True)
        return cmdline.EXIT_BAD_USAGE
    except OSError as exc:
        print(f"mower-ctl: operator.password_file: {exc}", file=sys.stderr, flush=True)
        return cmdline.EXIT_BAD_USAGE
    run = SimRun(
        sc,
        cfg,
        faults=faults,
        wait_start=args.wait_start,
        commands=tuple(args.command_at or ()),
        realtime=args.realtime,
        speedup=args.speedup,
        duration_s=args.duration,
        status=lambda line: print(line, flush=True),
        resets_s=tuple(args.reset_at or ()),
        rig=rig,
        ntrip_url=args.ntrip,
        record=Path(args.record) if args.record else None,
    )
    t0 = time.monotonic()
    summary = run.run()
    s = public(summary)
    clear = s["min_clearance_m"]
    print(
        f"{s['scenario']}: {'SUCCESS' if s['success'] else 'FAILED'} ({s['reason']}); "
        f"path {s['path_length_m']:.2f} m vs reference {s['reference_length_m']:.2f} m, "
        f"max deviation {s['max_deviation_m']:.3f} m, min clearance "
        f"{'-' if clear is None else round(clear, 3)} m, collisions {len(s['collisions'])}, "
        f"row crossings {s['row_crossings']}, "
        f"stops {len(s['stops'])}, final {s['final_state']}; sim {s['sim_time_s']:.1f} s in "
        f"{time.monotonic() - t0:.1f} s wall",
        flush=True,
    )
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(s, indent=2) + "\n")
    if args.plot:
        from mower_ctl.plot import plot_sim_run

        plot_sim_run(sc, summary, args.plot)
        print(f"plot: {args.plot}")
    return exit_code(s)

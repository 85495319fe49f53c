"""The safety supervisor: states, staleness timeouts, zones, the blade interlock, the gate.

States (docs/architecture.md): INIT -> IDLE -> RUNNING <-> PAUSED -> STOPPING -> STOPPED or back
to IDLE, and FAULT, which latches until an explicit :meth:`Supervisor.reset`. IDLE waits for an
operator's start (:meth:`Supervisor.command`; the simulation starts by itself), drives enabled
at zero speed, blade off. An operator's pause holds the robot PAUSED until resumed; an
operator's stop or abort, and a mission that completes on the vehicle, end in a controlled
stop back to IDLE; a stop that ends the run (SIGTERM, a simulation's mission complete) ends
in STOPPED. A stale or invalid source
means stop, never "all clear"; so does a LiDAR whose scans come but cannot see
(``lidar_blind``, mower_ctl/visibility.py), a flooded LiDAR link (``lidar_flooded``: its
scans come from a backlog) and a person near the path ahead
(``person_ahead``); a person within the blade's danger radius stops the blade. RTK
corrections older than their limit (``corrections_stale``) degrade the run without pausing
it: slow, blade off, before the receiver itself drops to float (``Decision.degraded``).
Below RTK fixed the robot slows and the blade stops, unless a good row fit holds it in its
lane (``lane_held``: the lane's trunk rows fitted in the scans, mower_ctl/rowfit.py): then it
mows on at full speed while a fix below fixed is in use; under RTK float, off a turn,
``pose_uncertain`` then judges the pose's sigma across the lane's rows, not its largest (along
the row it is the float's, decimetres; a single or DGPS fix's metres still pause). Without
any fix it slows and stops after ``gnss_no_fix_stop_s`` as before: along the row the position
is GNSS's.
:func:`gate` is the last stage before CAN: it may only reduce or zero a command, and NaN or
infinite values never pass. Pure: the loop feeds it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

from mower_base.messages import FixQuality
from mower_ctl.config.control import SafetyConfig


class State(str, Enum):
    INIT = "INIT"
    IDLE = "IDLE"  # up, drives enabled at zero speed, blade off: waiting for a start
    RUNNING = "RUNNING"
    PAUSED = "PAUSED"
    STOPPING = "STOPPING"
    STOPPED = "STOPPED"
    FAULT = "FAULT"


class Reason(str, Enum):
    """Why the supervisor is not RUNNING (or why it slows), one word each: the status line,
    the journal, the run summary and (later) the operator interface speak these."""

    INIT = "init"
    LIDAR_STALE = "lidar_stale"
    LIDAR_BLIND = "lidar_blind"  # scans come but cannot prove they see
    LIDAR_FLOODED = "lidar_flooded"  # the link is flooded: its scans are late data
    IMU_STALE = "imu_stale"
    POSE_STALE = "pose_stale"
    POSE_UNCERTAIN = "pose_uncertain"
    GNSS_LOST = "gnss_lost"
    POSE_RESET = "pose_reset"
    OBSTACLE_STOP_ZONE = "obstacle_stop_zone"
    PATH_BLOCKED = "path_blocked"  # beside the stop zone: the planner has no way past it
    INTRUSION = "intrusion"
    PERSON_AHEAD = "person_ahead"
    DRIVE_FAULT = "drive_fault"  # which drive and why: Decision.detail
    DRIVE_HEARTBEAT_LOST = "drive_heartbeat_lost"
    MISSION_COMPLETE = "mission_complete"
    ROW_END_MISMATCH = "row_end_mismatch"  # a block's row ends elsewhere than its map says
    OPERATOR_PAUSE = "operator_pause"  # held by an operator until resumed
    OPERATOR_STOP = "operator_stop"
    OPERATOR_ABORT = "operator_abort"
    OPERATOR_LINK_LOST = "operator_link_lost"  # the link policy 'pause': no broker for too long
    CORRECTIONS_STALE = "corrections_stale"  # RTK corrections too old: slow, blade off
    UNHELD_TOO_FAR = "unheld_too_far"  # driven too far below RTK fixed with no lane held
    SIGTERM = "sigterm"
    SIGINT = "sigint"

    def __str__(self) -> str:
        return self.value


# A sensor that is lost or cannot be trusted (systemd's readiness waits for none of these).
SENSOR_LOSS = frozenset(
    {
        Reason.LIDAR_STALE,
        Reason.LIDAR_BLIND,
        Reason.LIDAR_FLOODED,
        Reason.IMU_STALE,
        Reason.POSE_STALE,
        Reason.POSE_UNCERTAIN,
        Reason.GNSS_LOST,
    }
)


def reasons_text(reasons: tuple[Reason, ...], detail: tuple[str, ...] = ()) -> str:
    """``a,b,c``: each reason's word, a drive fault as the drives' own words."""
    words: list[str] = []
    for r in reasons:
        if r is Reason.DRIVE_FAULT and detail:
            words.extend(detail)
        else:
            words.append(r.value)
    return ",".join(words)


@dataclass(frozen=True, slots=True)
class Inputs:
    """What the supervisor looks at each tick; times are the loop clock's seconds."""

    now_s: float
    lidar_last_s: float | None
    imu_last_s: float | None
    pose_last_s: float | None
    gnss_quality: int  # of the last fix the pose filter used (FixQuality); 0 when none
    gnss_last_used_s: float | None  # that fix's time (a fix the gate rejects does not count)
    pose_sigma_xy_m: float
    drives_enabled: bool
    drive_heartbeat_age_s: float  # the oldest of all drives
    drive_faults: tuple[str, ...] = ()
    intrusion: bool = False
    pose_reset_s: float | None = None  # the pose filter re-initialized its position then
    lidar_blind_last_s: float | None = None  # the newest scan that came but could not see
    lidar_flooded: bool = False  # the receiver's link is flooded: its scans are late data
    person_ahead: bool = False  # a person near the planned path ahead (mower_ctl/people.py)
    person_near_blade: bool = False  # a person within the blade's danger radius
    standing: bool = False  # the vehicle stands (|speed| < STOPPED_SPEED_MPS)
    operator_link_lost: bool = False  # the link policy asks for a pause (no broker)
    corrections_stale: bool = False  # the RTK corrections are older than their limit
    lane_held: bool = False  # a good row fit holds the robot in its lane (issue 20)
    pose_sigma_across_m: float = math.inf  # the pose's sigma across that lane's rows
    path_blocked: bool = False  # the planner's rollout finds no way past (navigate.py)
    travelled_m: float = 0.0  # the fused pose's distance since the last tick (0 over a reset)
    turning: bool = False  # a block's headland turn or touch-up: no lane's rows to hold it


@dataclass(frozen=True, slots=True)
class Decision:
    state: State
    speed_scale: float  # 0..1 applied to the tracker's command
    reasons: tuple[Reason, ...]
    blade_on: bool
    detail: tuple[str, ...] = ()  # the drives' fault words behind Reason.DRIVE_FAULT
    degraded: tuple[Reason, ...] = ()  # slowed and blade off, not paused (corrections_stale)

    @property
    def text(self) -> str:
        return reasons_text(self.reasons, self.detail)


@dataclass
class Stop:
    t_s: float
    reason: str


# The vehicle stands below this speed: a controlled stop has come to rest.
STOPPED_SPEED_MPS = 0.02


def _age(now: float, t: float | None) -> float:
    return math.inf if t is None else now - t


@dataclass
class _Zone:
    debounce: int
    clear: int
    occupied: bool = False
    hits: int = 0
    misses: int = 0

    def update(self, occupied_now: bool) -> bool:
        if occupied_now:
            self.hits, self.misses = self.hits + 1, 0
            if self.hits >= self.debounce:
                self.occupied = True
        else:
            self.misses, self.hits = self.misses + 1, 0
            if self.misses >= self.clear:
                self.occupied = False
        return self.occupied


class Supervisor:
    """The state machine (module docstring). ``autostart``: a start needs no command (the
    simulation), and a reset fault resumes by itself; otherwise IDLE waits for an operator's
    start, and after a reset too."""

    def __init__(self, cfg: SafetyConfig, blade_enabled: bool = True, autostart: bool = False):
        self.cfg = cfg
        self.blade_enabled = blade_enabled
        self.autostart = autostart
        self.state = State.INIT
        self.fault_reasons: tuple[Reason, ...] = ()
        self.fault_detail: tuple[str, ...] = ()
        self.stops: list[Stop] = []
        self.faults: list[Stop] = []
        # each spell of degradation: its start and the reasons (``end_s`` once it ends)
        self.degradations: list[dict] = []
        self._stop_zone = _Zone(cfg.zone_debounce_scans, cfg.zone_clear_scans)
        self._slow_zone = _Zone(cfg.zone_debounce_scans, cfg.zone_clear_scans)
        self._clear_since_s: float | None = None
        self._started = autostart
        self._hold = False  # an operator's pause
        self.unheld_m = 0.0  # driven since RTK fixed or a held lane last placed the robot
        self._idle_stop: Reason | None = None  # a controlled stop that ends in IDLE
        self._stop_requested = False
        self._finished = False
        self._stopping_reason = Reason.INIT
        self.last: Decision = Decision(State.INIT, 0.0, (Reason.INIT,), False)

    # ------------------------------------------------------------ events

    def zones(self, stop_points: int, slow_points: int) -> None:
        """Per LiDAR scan: non-ground points inside the stop and slow zones."""
        self._stop_zone.update(stop_points >= self.cfg.stop_zone.min_points)
        self._slow_zone.update(slow_points >= self.cfg.slow_zone.min_points)

    def start(self) -> None:
        """The mission may run (from IDLE, once nothing pauses it)."""
        self._started = True

    def request_stop(self, reason: Reason | str) -> None:
        """Controlled stop that ends the run (SIGTERM, a simulation's mission complete):
        decelerate, then STOPPED."""
        if not self._stop_requested:
            self._stop_requested = True
            self._stopping_reason = Reason(reason)

    def stop_to_idle(self, reason: Reason) -> None:
        """Controlled stop, then IDLE (an operator's stop or abort, a vehicle's mission
        complete): the drives stay enabled, a start begins again."""
        self._idle_stop = reason
        self._started = False
        self._hold = False
        self.unheld_m = 0.0  # a start after it is the operator's: the turn's bound anew

    def finished_stopping(self) -> None:
        self._finished = True

    def reset(self) -> bool:
        """Explicit reset: leave FAULT (to IDLE) when nothing faulty remains."""
        if self.state is State.FAULT:
            self.state = State.IDLE
            self.fault_reasons = ()
            self.fault_detail = ()
            self._started = self.autostart
            self._hold = False
            self.unheld_m = 0.0  # an operator's act, as a stop is: the turn's bound anew
            return True
        return False

    def command(self, cmd: str) -> tuple[bool, str]:
        """An operator's start, pause, resume, stop or abort against the state now:
        (accepted, what it does or why it is refused). Reset is the guard's (it waits for the
        drives); an abort's end of the mission is the navigator's."""
        st, last = self.state, self.last
        if self._stop_requested:
            return False, f"the run is ending ({self._stopping_reason})"
        if st is State.FAULT:
            return False, f"fault latched: {last.text or 'fault'} (reset first)"
        if st is State.INIT:
            why = last.text if last.reasons and last.reasons != (Reason.INIT,) else ""
            return False, "not ready: " + (why or "the drives are not enabled yet")
        stopping = st is State.STOPPING or self._idle_stop is not None
        if cmd == "start":
            if stopping:
                return False, "stopping: start again once IDLE"
            if st is State.IDLE:
                if last.reasons:
                    return False, f"not ready: {last.text}"
                self._started = True
                return True, "starting the mission"
            if st is State.PAUSED and self._hold:
                self._hold = False
                return True, "resuming (held by an operator)"
            if st is State.PAUSED and Reason.UNHELD_TOO_FAR in last.reasons:
                return False, (
                    f"paused by {last.text}: it resumes once RTK fixed or a lane's rows are "
                    "back; a stop, then a start, drives on"
                )
            if st is State.PAUSED:
                return False, f"paused by {last.text}: it resumes by itself once clear"
            return False, "already running"
        if cmd == "pause":
            if st in (State.RUNNING, State.PAUSED) and not self._hold:
                self._hold = True
                return True, "pausing: controlled stop, blade off, held until resume"
            if self._hold:
                return False, "already paused by an operator"
            return False, f"nothing to pause ({st.value})"
        if cmd == "resume":
            if self._hold:
                self._hold = False
                return True, "resuming once nothing else pauses it"
            return False, f"not paused by an operator ({st.value})"
        if cmd in ("stop", "abort"):
            reason = Reason.OPERATOR_STOP if cmd == "stop" else Reason.OPERATOR_ABORT
            if stopping:
                if cmd == "abort" and self._idle_stop is Reason.OPERATOR_STOP:
                    self._idle_stop = reason
                    return True, "the mission ended; already stopping"
                return False, "already stopping"
            if st in (State.RUNNING, State.PAUSED) or (st is State.IDLE and self._started):
                self.stop_to_idle(reason)
                return True, "controlled stop, then IDLE" + (
                    "; the mission's progress kept" if cmd == "stop" else "; the mission ended"
                )
            if cmd == "abort" and st is State.IDLE:
                return True, "the mission ended (IDLE)"
            return False, f"not moving ({st.value})"
        return False, f"not a supervisor command: {cmd!r}"

    # ------------------------------------------------------------ the decision

    def _hazards(self, i: Inputs) -> tuple[list[Reason], list[Reason], float]:
        """(faults that latch, reasons to pause, speed scale)."""
        c, now = self.cfg, i.now_s
        faults = [Reason.DRIVE_FAULT] if i.drive_faults else []
        if i.drives_enabled and i.drive_heartbeat_age_s > c.drive_heartbeat_timeout_s:
            faults.append(Reason.DRIVE_HEARTBEAT_LOST)
        pause: list[Reason] = []
        if _age(now, i.lidar_last_s) > c.lidar_timeout_s:  # a scan that cannot see is none
            blind = _age(now, i.lidar_blind_last_s) <= c.lidar_timeout_s
            pause.append(Reason.LIDAR_BLIND if blind else Reason.LIDAR_STALE)
        if i.lidar_flooded:
            pause.append(Reason.LIDAR_FLOODED)
        if _age(now, i.imu_last_s) > c.imu_timeout_s:
            pause.append(Reason.IMU_STALE)
        if _age(now, i.pose_last_s) > c.pose_timeout_s:
            pause.append(Reason.POSE_STALE)
        # in a held lane under RTK float the pose is judged across its rows: along them it is
        # the float's (decimetres, honest), and the trunks that bound the lane are beside the
        # robot; a single or DGPS fix (metres along the row) and a turn judge the largest
        across = self._lane_holds(i) and i.gnss_quality == FixQuality.RTK_FLOAT and not i.turning
        sigma = i.pose_sigma_across_m if across else i.pose_sigma_xy_m
        if not (sigma <= c.max_sigma_xy_m):  # NaN counts as bad
            pause.append(Reason.POSE_UNCERTAIN)
        if _age(now, i.gnss_last_used_s) > c.gnss_no_fix_stop_s:
            pause.append(Reason.GNSS_LOST)
        if _age(now, i.pose_reset_s) < c.pose_reset_pause_s:
            pause.append(Reason.POSE_RESET)
        if self._stop_zone.occupied:
            pause.append(Reason.OBSTACLE_STOP_ZONE)
            if i.path_blocked:  # it will not clear by itself: say why
                pause.append(Reason.PATH_BLOCKED)
        if i.intrusion:
            pause.append(Reason.INTRUSION)
        if i.person_ahead:
            pause.append(Reason.PERSON_AHEAD)
        if i.operator_link_lost:
            pause.append(Reason.OPERATOR_LINK_LOST)
        if self.unheld_m > c.unheld_drive_max_m:
            pause.append(Reason.UNHELD_TOO_FAR)
        scale = 1.0
        if not self._placed(i):
            scale = min(scale, c.degraded_speed_scale)
        if self._slow_zone.occupied:
            scale = min(scale, c.slow_speed_scale)
        if i.corrections_stale:
            scale = min(scale, c.degraded_speed_scale)
        return faults, pause, scale

    @classmethod
    def _placed(cls, i: Inputs) -> bool:
        """RTK fixed, or a held lane standing in for it: full speed, and the turn's bound
        starts again."""
        return i.gnss_quality == FixQuality.RTK_FIXED or cls._lane_holds(i)

    @staticmethod
    def _lane_holds(i: Inputs) -> bool:
        """A held lane stands in for RTK fixed while a fix below it is in use (float, DGPS,
        single: the position along the row); without any fix the robot slows as before."""
        return i.lane_held and i.gnss_quality > 0

    def _degraded(self, i: Inputs) -> tuple[Reason, ...]:
        degraded = (Reason.CORRECTIONS_STALE,) if i.corrections_stale else ()
        spells = self.degradations
        if degraded and (not spells or spells[-1]["end_s"] is not None):
            spells.append({"t_s": i.now_s, "end_s": None, "reason": reasons_text(degraded)})
        elif not degraded and spells and spells[-1]["end_s"] is None:
            spells[-1]["end_s"] = i.now_s
        return degraded

    def update(self, i: Inputs) -> Decision:
        # the distance driven on a turn (a block's headland turn or touch-up) on a pose
        # neither RTK fixed nor held by a lane: under the canopy a float's error is
        # decimetres and its sigma says less. Past safety.unheld_drive_max_m the robot stops
        # until either returns, or an operator's stop or abort (stop_to_idle) ends the spell.
        # Only driving counts: a paused or standing robot's pose wanders with the float. On
        # a pass the rules below the lane hold apply as before.
        if not i.turning or self._placed(i):
            self.unheld_m = 0.0
        elif self.state is State.RUNNING and not i.standing:
            self.unheld_m += i.travelled_m
        faults, pause, scale = self._hazards(i)
        degraded = self._degraded(i)
        held = [*pause, Reason.OPERATOR_PAUSE] if self._hold else pause
        st = self.state
        if faults and st not in (State.FAULT, State.STOPPED):
            self.fault_reasons = tuple(faults)
            self.fault_detail = tuple(i.drive_faults)
            words = reasons_text(self.fault_reasons, self.fault_detail)
            self.faults.append(Stop(i.now_s, words))
            if st in (State.RUNNING, State.PAUSED, State.STOPPING):
                self.stops.append(Stop(i.now_s, words))
            st = State.FAULT
            self._idle_stop = None
        elif st is State.FAULT:
            pass  # latched
        elif self._stop_requested and st not in (State.STOPPED,):
            if st is not State.STOPPING and st in (State.RUNNING, State.PAUSED):
                self.stops.append(Stop(i.now_s, self._stopping_reason.value))
            st = State.STOPPED if self._finished else State.STOPPING
        elif self._idle_stop is not None:
            if st in (State.RUNNING, State.PAUSED):
                self.stops.append(Stop(i.now_s, self._idle_stop.value))
                st = State.STOPPING
            if st is State.STOPPING:
                self._stopping_reason = self._idle_stop
                if i.standing:
                    st = State.IDLE
            if st is not State.STOPPING:
                self._idle_stop = None
        elif st is State.INIT:
            if i.drives_enabled and not pause:
                st = State.IDLE
        elif st is State.IDLE:
            if self._started and not pause:
                st = State.RUNNING
        elif st is State.RUNNING:
            if held:
                st = State.PAUSED
                self.stops.append(Stop(i.now_s, reasons_text(tuple(held))))
                self._clear_since_s = None
        elif st is State.PAUSED:
            if held:
                self._clear_since_s = None
            else:
                if self._clear_since_s is None:
                    self._clear_since_s = i.now_s
                if i.now_s - self._clear_since_s >= self.cfg.resume_delay_s:
                    st = State.RUNNING
        self.state = st
        reasons: tuple[Reason, ...]
        detail: tuple[str, ...] = ()
        if st is State.FAULT:
            reasons, detail = self.fault_reasons, self.fault_detail
        elif st is State.STOPPING or st is State.STOPPED:
            reasons = (self._stopping_reason,)
        else:
            reasons = tuple(held)
        good_fix = (
            i.gnss_quality == FixQuality.RTK_FIXED
            and i.pose_sigma_xy_m <= self.cfg.blade_max_sigma_xy_m
        ) or self._lane_holds(i)  # in a held lane the blade mows where the rows say
        blade = (
            self.blade_enabled
            and st is State.RUNNING
            and good_fix
            and not pause
            and not degraded
            and not i.person_near_blade
        )
        self.last = Decision(
            st, scale if st is State.RUNNING else 0.0, reasons, blade, detail, degraded
        )
        return self.last


@dataclass(frozen=True, slots=True)
class Gated:
    left_mps: float
    right_mps: float
    blade_on: bool
    reduced: bool = field(default=False)


def gate(left_mps: float, right_mps: float, d: Decision, max_wheel_mps: float) -> Gated:
    """The last stage before CAN: only reduces or zeroes; NaN/inf become zero (and stop).

    Outside RUNNING both wheels are zero. In RUNNING no wheel may exceed
    ``speed_scale * max_wheel_mps``; a command over that cap is scaled down as a whole (the
    curvature stays), one within it passes unchanged (the tracker already slowed down).
    """
    if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
        return Gated(0.0, 0.0, False, True)
    if d.state is not State.RUNNING:
        return Gated(0.0, 0.0, False, bool(left_mps or right_mps))
    cap = min(max(d.speed_scale, 0.0), 1.0) * max_wheel_mps
    peak = max(abs(left_mps), abs(right_mps))
    k = 1.0 if peak <= cap else cap / peak
    return Gated(left_mps * k, right_mps * k, d.blade_on, k < 1.0)


@dataclass
class _Track:
    x_m: float
    y_m: float
    misses: int = 0


class IntrusionMonitor:
    """Something that *appears* close ahead (a person stepping in) stops the vehicle.

    Static obstacles are seen from far away and avoided by the planner; an obstacle that
    was not in the previous scans and shows up inside the intrusion box (vehicle frame) is
    an intruder. The vehicle stays stopped while anything remains near the intruder's last
    place, and resumes ``clear_scans`` scans after it has gone.
    """

    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.known: list[tuple[float, float]] = []
        self.history = 0
        self.intruders: list[_Track] = []

    @property
    def active(self) -> bool:
        return bool(self.intruders)

    def forget(self) -> None:
        """After a gap in the LiDAR's sight (silent, blind, flooded): a static obstacle that
        reappears close is no intruder. Judge again from scratch, as at the start (people
        are recognised by their size meanwhile: mower_ctl/people.py)."""
        self.known = []
        self.history = 0
        self.intruders = []

    def shift(self, dx_m: float, dy_m: float) -> None:
        """Move what was seen (world frame): the pose it was placed with jumped by (dx, dy)."""
        self.known = [(x + dx_m, y + dy_m) for x, y in self.known]
        for t in self.intruders:
            t.x_m += dx_m
            t.y_m += dy_m

    def update(
        self,
        world_xy: list[tuple[float, float]],
        vehicle_xy: list[tuple[float, float]],
        also_seen_xy: Sequence[tuple[float, float]] = (),
    ) -> bool:
        """``world_xy``/``vehicle_xy``: this scan's obstacles; ``also_seen_xy`` (world): what
        else it saw (the trunks of the rows), never an intruder, and known for the next scan:
        a trunk that a change of lane turns from a row member into an obstacle did not
        appear (bench_mission seed 3: two row-end trunks held the robot PAUSED for ever)."""
        c = self.cfg
        z = c.intrusion_zone
        match = c.intrusion_match_m

        def near(p: tuple[float, float], pts: list[tuple[float, float]], r: float) -> bool:
            return any(math.hypot(p[0] - q[0], p[1] - q[1]) <= r for q in pts)

        if self.history >= c.intrusion_history_scans:
            for w, v in zip(world_xy, vehicle_xy, strict=True):
                inside = z.x_min_m <= v[0] <= z.x_max_m and abs(v[1]) <= z.half_width_m
                if (
                    inside
                    and not near(w, self.known, match)
                    and not near(w, [(t.x_m, t.y_m) for t in self.intruders], match)
                ):
                    self.intruders.append(_Track(w[0], w[1]))
        for t in self.intruders:
            here = [w for w in world_xy if math.hypot(w[0] - t.x_m, w[1] - t.y_m) <= 2 * match]
            if here:
                t.x_m, t.y_m = here[0]
                t.misses = 0
            else:
                t.misses += 1
        self.intruders = [t for t in self.intruders if t.misses < c.zone_clear_scans]
        # what the robot has seen recently (intruders excluded: they stay intruders)
        self.known = [
            w for w in world_xy if not near(w, [(t.x_m, t.y_m) for t in self.intruders], match)
        ] + list(also_seen_xy)
        self.history += 1
        return self.active

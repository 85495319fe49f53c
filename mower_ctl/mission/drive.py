"""Driving a block's plan: each pass by the paper's planner in its own row frame, each headland
turn on the planned turn's own curvature with feedback on the offset and heading error from
it (a pivot by pure pursuit of its points), and the hand-over between them.

:class:`BlockNavigator` stands where :class:`mower_ctl.navigate.Navigator` stands in the tick
(the same ``replan``/``track``/``restart``/``progress``), and drives one Navigator per pass, in
the pass's drive frame (``PlannedPass.drive_frame``: centred on the pass line, as the paper's
row field pulls to the centre line) with the width of twice the distance to the nearer trunk
line; perception keeps the real lane's rows (``lane_geometry``). ``rows`` is the frame in force;
the controller moves its other stages onto it when it changes (at a turn's start: the next
pass's frame, so the obstacle memory and the safety zones are in the frame the robot enters).

A turn is followed at ``mission.turn_speed_mps`` (slowed by the supervisor's scale as a pass is)
with the rollout ahead of the robot as the reference, so the stop and slow zones follow the
turn. It hands over to the pass within ``HANDOVER_M`` of its end (the next pass's start), or
on crossing the pass's start line within twice that, once aligned: the lateral offset from
the pass line and the heading error within ``mission.align_lateral_m`` and
``align_heading_deg``. A robot not yet aligned there follows the pass line on, at most
``ALIGN_EXTRA_M``, until it is; one still not aligned then is handed over all the same,
counted and logged (the lane's planner steers it onto the pass).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from mower_base.messages import Pose2D
from mower_ctl.config import Config
from mower_ctl.config.lidar import seen_whole_from_m
from mower_ctl.config.planner import PLUS_ROW_HARD_M
from mower_ctl.control import MotionLimiter, pure_pursuit_curvature
from mower_ctl.frame import Progress, Seen, Tracking
from mower_ctl.geo import vehicle_to_world_xy
from mower_ctl.mission.plan import MissionPlan, PlannedPass
from mower_ctl.mission.rowend import row_end_disagreement
from mower_ctl.mission.touchup import Shadow, known, shadows, touch_up
from mower_ctl.mission.turns import NoTurn, Turn
from mower_ctl.navigate import DetourLane, Navigator, Pass, row_pose
from mower_ctl.safety import Decision, State

log = logging.getLogger(__name__)
SEARCH_AHEAD = 40  # turn points searched ahead of the last nearest one
MAX_MEMBER_SCANS = 600  # the row members of this many scans are kept along a pass
HANDOVER_M = 0.2  # the turn ends this far before its end (or at the pass's start line)
ALIGN_EXTRA_M = 1.0  # and, not yet aligned there, follows the pass line this much further
RESUME_SAME_M = 0.3  # a resumed turn's stretches this much farther than the nearest are as near
# A touch-up's path keeps touchup.ZONE_MARGIN_M (0.15 m) beyond the stop zone's band from the
# obstacles it goes round, where they were remembered when its pass ended. The memory moves
# with the pose it was seen from: under RTK float the obstacle of the missions' canopy block
# moved 0.2 m across the line as the robot came back to it, its disc reached into the stop
# zone and the robot waited there for minutes. Once one of them is remembered this far from
# where the leg was planned round it, the leg is planned again round where it is now and
# followed on from the robot's place on it (as a resumed turn is).
TOUCH_UP_REPLAN_M = 0.05
TOUCH_UP_MATCH_M = 0.5  # the remembered obstacle nearest a touch-up's, within this, is it
# Only an obstacle that is still seen whole (config/lidar.seen_whole_from_m) moves the leg.
# Nearer, a short obstacle is seen in part or not at all: 0.34 m of wander on a campaign's
# orchard (seed 1, orchard 14), where the robot drove into it; a bisection of that collision
# found the re-planning (legs, and the stop zone that follows them, round the remembered
# place). There the old leg stays and the stop zone decides.
# A new leg is taken only where the robot is this near its place on it: a leg round the other
# side of an obstacle is twice the clearance (1.4 m or more) away, a bulb that starts a little
# earlier or later some decimetres (0.33 m on its ramp for an obstacle moved by 0.12 m)
TOUCH_UP_STAY_M = 0.5
# A turn with no pivot is followed by its own curvature plus feedback on the offset and the
# heading error from it (k = k_path - TURN_GAIN_D_PER_M2 e_d - TURN_GAIN_H_PER_M sin e_h, the
# linear path-tracking law of a unicycle per metre travelled: e_d'' + 2 zeta w e_d' + w^2 e_d
# = 0 with w = 2.5 per metre, zeta = 1). Pure pursuit alone cuts a 0.8 m arc by about 0.25 m
# at a 0.6 m look-ahead and leaves the turn's end with a heading error: the outline would
# leave the checked path, and the entry would have to be longer to realign.
TURN_GAIN_D_PER_M2 = 6.25
TURN_GAIN_H_PER_M = 5.0
# Beyond these the linear law is out of its range (6.25 e_d outgrows the heading term's 5 at
# 0.8 m, and from 1.2 m off a robot swings round by 150 degrees or more before it converges):
# pure pursuit of the path ahead brings it back instead.
TURN_LAW_MAX_OFFSET_M = 0.3
TURN_LAW_MAX_HEADING_RAD = math.radians(60.0)


@dataclass
class Leg:
    """What the robot is doing: a pass, or the turn before pass ``index``."""

    kind: str  # "pass" or "turn"
    index: int  # the pass (driven, or turned towards)
    started_s: float | None = None


class BlockNavigator:
    def __init__(self, cfg: Config, plan: MissionPlan, resume: dict | None = None):
        """``resume``: an interrupted block's record (mower_ctl/mission_progress.py): its
        passes done, and the pass (from the metres along it) or the turn it was in."""
        self.cfg = cfg
        self.plan = plan
        self._seen_whole_from_m = seen_whole_from_m(
            cfg.lidar.model, cfg.lidar.mount, cfg.perception.ground_threshold_m
        )
        self.resumed_from = resume  # the record it started from (a recording keeps it)
        self.limiter = MotionLimiter(cfg.control, cfg.drives.track_width_m)
        self._lengths_m = [p.length_m for p in plan.passes]
        self.turn_times_s: list[float] = []
        self.touch_up_times_s: list[float] = []
        self.touch_ups_m: list[float] = []  # each touch-up leg's length (mission/touchup.py)
        self.touch_ups_unfit = 0  # shadows left: no room round the obstacles
        # the turn in force, a touch-up: the shadows it goes round and what else it keeps clear of
        self._touch_up: tuple[list[Shadow], list[Shadow]] | None = None
        self.touch_up_replans = 0  # touch-ups planned again round where their obstacles moved
        self._touch_up_tried: list[Shadow] | None = None  # where a new plan last did not fit
        self._resume_fraction: float | None = None  # how far into its turn a record was
        self.handovers_misaligned = 0
        self.handover_errors: list[tuple[float, float]] = []  # (lateral m, heading deg)
        self.turn_tracking_max_m = 0.0  # the farthest off a turn's path (curvature-followed)
        self.passes_done: list[int] = []  # each pass as it ended, in order
        self._members: list[np.ndarray] = []  # the row members seen along this pass
        self.row_end_mismatch: str | None = None  # why the last pass's end disagreed
        self._nav: Navigator | None = None
        self._trees_enu_m = np.vstack([r.trees_enu_m for r in plan.map.rows])
        self._detours_before = 0  # of the passes' navigators before this one
        self._start(0)
        if resume is not None:
            self._resume(resume)

    # ------------------------------------------------------------ state

    def _start(self, index: int) -> None:
        self.leg = Leg("pass", index)
        self._driven_sd: list[tuple[float, float]] = []  # where the robot went on this pass
        self.mission_done = False
        self.reference_sd: np.ndarray | None = None
        self._nav = self._pass_navigator(index)
        self._turn_sd: np.ndarray | None = None
        self._turn_k: np.ndarray | None = None
        self._turn_i = 0

    def _resume(self, rec: dict) -> None:
        self.passes_done = [int(k) for k in rec["passes_done"]]
        index = int(rec["pass"])
        if rec["leg"] == "turn":
            leg = None
            if rec.get("touch_up"):  # the touch-up after pass index - 1, again
                f = self.plan.passes[index - 1].drive_frame
                found, others = (
                    [Shadow(*map(float, f.to_row(x, y)), float(r)) for x, y, r in rec.get(k, [])]
                    for k in ("touch_up", "touch_up_others")
                )
                leg = self._touch_up_leg(index - 1, found, others)
            self._enter_turn(index, None, leg)
            self._turn_i = -1  # found from the pose at the first tick
            self._resume_fraction = rec.get("turn_fraction")
        else:
            self.leg = Leg("pass", index)
            self._nav = self._pass_navigator(index, float(rec.get("s_m", 0.0)))
        log.info(
            "resuming the block at %s %d (%d passes done)",
            rec["leg"],
            index + 1,
            len(self.passes_done),
        )

    def snapshot(self, pose: Pose2D | None) -> dict:
        """What the progress record holds of the navigator (mower_ctl/mission_progress.py)."""
        rec = {
            "leg": self.leg.kind,
            "pass": self.leg.index,
            "passes_done": list(self.passes_done),
            "done": self.mission_done,
        }
        if pose is not None:
            rec["pose"] = [round(pose.x_m, 3), round(pose.y_m, 3), round(pose.yaw_rad, 4)]
            if not self.turning:
                rec["s_m"] = round(self.rows.to_row(pose.x_m, pose.y_m)[0], 3)
        if self.turning and self._turn_sd is not None:
            if self._turn_i < 0:  # resumed or planned again, its place not found yet
                fraction = self._resume_fraction or 0.0
            else:
                fraction = self._turn_i / max(len(self._turn_sd) - 1, 1)
            rec["turn_fraction"] = round(fraction, 3)
        if self.turning and self._touch_up:
            f = self.plan.passes[self.leg.index - 1].drive_frame
            for key, discs in zip(("touch_up", "touch_up_others"), self._touch_up, strict=True):
                rec[key] = [
                    [*(round(float(v), 3) for v in f.to_enu(o.s_m, o.d_m)), round(o.radius_m, 3)]
                    for o in discs
                ]
        return rec

    @property
    def detours(self) -> int:
        """Passes that were blocked in their corridor and went round in the lane."""
        return self._detours_before + self._nav.detours

    def _detour_lane(self, p: PlannedPass) -> DetourLane | None:
        """The lane a blocked pass goes round in, when it is wider than the pass's corridor
        and holds the pass's line inside the room the planner keeps from its edges (else the
        pass's goal lies in blocked cells and the lane's field cannot lead to it)."""
        width_m, centre_d_m = p.lane_in_drive_frame
        c = self.cfg
        room = width_m / 2.0 - c.control.half_width_m - PLUS_ROW_HARD_M
        room -= c.planner[c.control.planner_set].plus_grid_m
        if width_m <= p.drive_width_m or abs(centre_d_m) > room:
            return None
        return DetourLane(width_m, centre_d_m)

    def _pass_navigator(self, index: int, from_s_m: float = 0.0) -> Navigator:
        if self._nav is not None:
            self._detours_before += self._nav.detours
        p = self.plan.passes[index]
        self._frame = p.drive_frame
        end = (p.length_m, 0.0)
        start = (min(max(from_s_m, 0.0), p.length_m - 2 * self.cfg.control.goal_tolerance_m), 0.0)
        nav = Navigator(
            self.cfg,
            self._frame,
            p.drive_width_m,
            (Pass(start, end),),
            detour=self._detour_lane(p),
            label=f"pass {index + 1} (lane {p.lane.id})",
        )
        nav.limiter = self.limiter  # one speed across passes and turns
        return nav

    @property
    def pass_index(self) -> int:
        return self.leg.index

    @property
    def current(self) -> PlannedPass:
        return self.plan.passes[self.leg.index]

    @property
    def rows(self):
        """The frame in force: the pass's drive frame (centred on its line)."""
        return self._frame

    @property
    def row_width_m(self) -> float:
        return self.current.drive_width_m

    @property
    def lane_geometry(self) -> tuple[tuple[float, float], float, float, np.ndarray, np.ndarray]:
        """The lane of the pass in force: origin, bearing (the driving direction), the width
        between its trunk lines, and its mapped trunks (K, 2) in ENU, for perception's row
        members and the position along the row; and every tree of the block (M, 2) in ENU (a
        tree of another row is no person). During a touch-up, the lane of the pass it mows
        again, the other way (the robot drives back along it, and forward again), for the
        whole leg: its closing turn into the next pass's lane too, where the rows of the old
        lane are out of sight or refused by the filter's gate; the next pass's lane from the
        hand-over. With the next pass's lane, often another (passes skip lanes), no fit held
        the robot in the lane it mowed, and under the canopy the blade stayed off there."""
        p = self.current
        f = p.frame
        if self.turning and self._touch_up is not None:
            p = self.plan.passes[self.leg.index - 1]
            f = p.frame.reversed_at(p.lane.length_m)
        lane = p.lane
        trunks = np.vstack((lane.left.trees_enu_m, lane.right.trees_enu_m))
        return f.origin_enu_m, f.bearing_deg, lane.width_m, trunks, self._trees_enu_m

    @property
    def planner(self):
        return self._nav.planner

    @property
    def turning(self) -> bool:
        return self.leg.kind == "turn"

    def restart(self) -> None:
        """The mission from its first pass (a start after an abort or a completed mission)."""
        self.passes_done.clear()
        self._start(0)

    def progress(self, pose: Pose2D | None) -> Progress | None:
        if pose is None:
            return None
        total, n = sum(self._lengths_m), len(self._lengths_m)
        if self.mission_done:
            return Progress(n - 1, n, total, 0.0)
        i = self.leg.index
        done = sum(self._lengths_m[:i])
        if not self.turning:
            s, _ = self.rows.to_row(pose.x_m, pose.y_m)
            done += min(max(s, 0.0), self._lengths_m[i])
        return Progress(i, n, done, total - done)

    # ------------------------------------------------------------ the tick

    def replan(self, pose: Pose2D | None, seen: Seen | None, now: float) -> bool:
        """The replan task's work (after the command is on the bus): the pass's field, or in
        a touch-up, a new leg round where its obstacles are remembered now (2.8 ms median to
        plan: too much for the control task's budget). True when either changed."""
        if self.mission_done:
            return False
        if self.turning:
            # not on the tick the touch-up began: that tick's sight was made in the ended
            # pass's frame, the navigator is in the next pass's (it read the obstacles 0.33 m
            # off on the test block)
            if self._touch_up is None or seen is None or pose is None or self.leg.started_s == now:
                return False
            return self._follow_touch_up(seen, pose)
        return self._nav.replan(pose, seen, now)

    def track(
        self, pose: Pose2D | None, seen: Seen | None, previous: Decision, dt: float, now: float
    ) -> Tracking:
        complete = blocked = False
        wanted = (0.0, 0.0)
        running = previous.state is State.RUNNING
        if self.mission_done:
            self.reference_sd = None
        elif self.turning:
            wanted = self._turn(pose, seen, previous, dt, now, running)
        else:
            if seen is not None and len(seen.row_members_enu_m):
                self._members.append(seen.row_members_enu_m)
            if pose is not None and running:
                self._driven_sd.append(self.rows.to_row(pose.x_m, pose.y_m))
            t = self._nav.track(pose, seen, previous, dt, now)
            wanted, self.reference_sd, blocked = t.wanted_mps, t.reference_sd, t.blocked
            if t.mission_complete_now:
                self._check_row_end(pose)
                complete = self._pass_ended(seen, now)
        if not running:
            self.limiter.reset()
        return Tracking(
            wanted_mps=wanted,
            reference_sd=self.reference_sd,
            pass_index=self.leg.index,
            mission_done=self.mission_done,
            mission_complete_now=complete,
            progress=self.progress(pose),
            blocked=blocked,
            turning=self.turning,
        )

    def _check_row_end(self, pose: Pose2D) -> None:
        p = self.current
        members = (
            np.vstack(self._members[-MAX_MEMBER_SCANS:]) if self._members else np.zeros((0, 2))
        )
        self._members = []
        why = row_end_disagreement(
            members, p.lane, p.forward, (pose.x_m, pose.y_m), self.cfg.mission.row_end_tolerance_m
        )
        if why is not None:
            log.warning("pass %d: %s", self.leg.index + 1, why)
            self.row_end_mismatch = why

    def _pass_ended(self, seen: Seen | None, now: float) -> bool:
        i = self.leg.index
        self.passes_done.append(i)
        if i + 1 >= len(self.plan.passes):
            self.mission_done = True
            log.info("block done: %d passes", len(self.passes_done))
            return True
        turn = self.plan.turns[i]
        leg = None
        if seen is not None:
            c = self.cfg
            driven = np.array(self._driven_sd) if self._driven_sd else np.zeros((0, 2))
            found = shadows(
                self.current,
                seen.obstacles_sd,
                seen.radii_m,
                seen.persons,
                driven,
                c.mission,
                c.control.obstacle_inflation_m,
            )
            if found:
                everything = known(
                    seen.obstacles_sd, seen.radii_m, seen.persons, c.safety.person_clearance_m
                )
                others = [o for o in everything if o not in found]
                leg = self._touch_up_leg(i, found, others)
        self._enter_turn(i + 1, now, leg)
        if leg is not None:
            self.touch_ups_m.append(leg.length_m - turn.length_m)
            log.info(
                "pass %d done; a touch-up round %d obstacle(s) (%.1f m), then %s to pass %d",
                i + 1,
                len(self._touch_up[0]) if self._touch_up else 0,
                leg.length_m - turn.length_m,
                turn.type,
                i + 2,
            )
        else:
            log.info("pass %d done; %s (%.1f m) to pass %d", i + 1, turn.type, turn.length_m, i + 2)
        return False

    def _touch_up_leg(
        self, i: int, found: list[Shadow], others: list[Shadow], again: bool = False
    ) -> Turn | None:
        """The touch-up after pass ``i`` round ``found``, clear of ``others``
        (mission/touchup.py); None when it does not fit (a shadow left, counted, unless
        ``again``: a leg planned anew whose old one goes on)."""
        c, plan = self.cfg, self.plan
        try:
            leg = touch_up(
                plan.passes[i],
                plan.turns[i],
                found,
                others,
                plan.space,
                plan.radius_m,
                c.mission.allow_pivot,
                c.safety.stop_zone.half_width_m,
            )
        except NoTurn as exc:
            if again:
                log.info("pass %d: its touch-up goes on as planned: %s", i + 1, exc)
                return None
            self.touch_ups_unfit += 1
            log.warning("pass %d: its obstacles' shadow is left: %s", i + 1, exc)
            return None
        self._touch_up = (found, others)
        self._touch_up_tried = None
        return leg

    def _enter_turn(self, index: int, now: float | None, leg: Turn | None = None) -> None:
        """The turn before pass ``index`` (or ``leg``, a touch-up ending in it), followed in
        that pass's drive frame."""
        if leg is None:
            self._touch_up = None
        self.leg = Leg("turn", index, now)
        self._frame = self.current.drive_frame
        poses = (leg if leg is not None else self.plan.turns[index - 1]).poses
        turn = self.rows.to_row_array(poses[:, :2])
        step = np.hypot(*np.diff(turn, axis=0).T)
        # the pass line continues the turn: a robot not yet aligned at the turn's end
        # follows it (at most ALIGN_EXTRA_M) until it is
        s_extra = np.arange(1, int(ALIGN_EXTRA_M / 0.1) + 1) * 0.1
        extra = np.column_stack([s_extra, np.zeros(len(s_extra))])
        self._turn_sd = np.vstack([turn, extra])
        self._turn_left_m = np.concatenate([np.cumsum(step[::-1])[::-1], [0.0], -s_extra])
        self._turn_i = 0
        k = poses[:, 3]
        # a pivot turns in place: pure pursuit of its points (no curvature to feed forward)
        self._turn_k = None if np.isnan(k).any() else np.concatenate([k, np.zeros(len(s_extra))])

    def _turn(
        self,
        pose: Pose2D | None,
        seen: Seen | None,
        previous: Decision,
        dt: float,
        now: float,
        running: bool,
    ) -> tuple[float, float]:
        if pose is None:
            return 0.0, 0.0
        rp = row_pose(self.rows, pose)
        path = self._turn_sd
        if self._turn_i < 0:  # resumed mid-turn: the nearest point of the whole turn
            self._turn_i = _nearest_heading_along(path, rp, self._resume_fraction)
        hi = min(len(path), self._turn_i + SEARCH_AHEAD)
        near = path[self._turn_i : hi]
        self._turn_i += int(np.argmin(np.hypot(near[:, 0] - rp.s_m, near[:, 1] - rp.d_m)))
        left_m = float(self._turn_left_m[self._turn_i])  # to the pass's start (s = 0)
        end = left_m <= HANDOVER_M or (left_m <= 2 * HANDOVER_M and rp.s_m >= 0.0)
        if end and (self._aligned(rp) or left_m <= HANDOVER_M - ALIGN_EXTRA_M):
            self._hand_over(rp, now)
            self._nav.replan(pose, seen, now)  # the lane's field at once: no tick without one
            t = self._nav.track(pose, seen, previous, dt, now)
            self.reference_sd = t.reference_sd
            return t.wanted_mps
        ahead = path[self._turn_i :]
        step = np.hypot(*np.diff(ahead, axis=0).T)
        keep = int(np.searchsorted(np.cumsum(step), self.cfg.control.lookahead_m)) + 2
        self.reference_sd = np.vstack([[rp.s_m, rp.d_m], ahead[:keep]])
        if not running:
            return 0.0, 0.0
        errors = self._turn_errors(rp)
        k = self._turn_curvature(errors) if self._turn_k is not None else None
        if k is None:  # a pivot, or too far off the path for the linear law
            k = pure_pursuit_curvature(ahead[:keep], rp, self.cfg.control.pursuit_m)
        v = self.cfg.mission.turn_speed_mps * previous.speed_scale
        return self.limiter.wheels(self.limiter.step(v, k, dt))

    def _follow_touch_up(self, seen: Seen, pose: Pose2D) -> bool:
        """The touch-up planned again once an obstacle it goes round is remembered
        TOUCH_UP_REPLAN_M or more from where it was (module docstring); True when it was.
        The old leg stays when the new one does not fit, when the nearest remembered thing
        could be a person (never taken for the obstacle), and when the robot is not on the
        new leg (it would go round the other side: the robot would have to cross over)."""
        found, others = self._touch_up
        if not len(seen.obstacles_sd):
            return False
        f = self.plan.passes[self.leg.index - 1].drive_frame
        now_enu = self.rows.to_enu_array(seen.obstacles_sd)
        moved, matched, drift = [], set(), 0.0
        rp = row_pose(self.rows, pose)
        mount = self.cfg.lidar.mount
        sensor = vehicle_to_world_xy(np.array([mount.x_m, mount.y_m]), pose)
        whole_from_m = self._seen_whole_from_m
        for o in self._touch_up_tried or found:
            x, y = f.to_enu(o.s_m, o.d_m)
            dist = np.hypot(now_enu[:, 0] - x, now_enu[:, 1] - y)
            dist[list(matched)] = np.inf  # one remembered obstacle is one of the leg's
            k = int(np.argmin(dist))
            if dist[k] > TOUCH_UP_MATCH_M:  # forgotten or not seen: where it was planned
                moved.append(o)
                continue
            if seen.persons[k]:
                return False
            matched.add(k)
            near_face_m = math.dist(now_enu[k], sensor) - float(seen.radii_m[k])
            if near_face_m < whole_from_m:  # seen in part or not at all: where it was planned
                moved.append(o)
                continue
            drift = max(drift, float(dist[k]))
            s, d = f.to_row(*now_enu[k])
            moved.append(Shadow(float(s), float(d), float(seen.radii_m[k])))
        if drift < TOUCH_UP_REPLAN_M:
            return False
        sd = np.array(f.to_row_array(now_enu)).reshape(-1, 2)
        everything = known(sd, seen.radii_m, seen.persons, self.cfg.safety.person_clearance_m)
        rest = [e for j, e in enumerate(everything) if j not in matched]
        i, started_s = self.leg.index - 1, self.leg.started_s
        if self._turn_i < 0:  # resumed, its place not found yet: the record's fraction
            fraction = self._resume_fraction
        else:
            fraction = self._turn_i / max(len(self._turn_sd) - 1, 1)
        leg = self._touch_up_leg(i, moved, rest, again=True)
        if leg is not None:
            path = self.rows.to_row_array(leg.poses[:, :2])
            at = path[_nearest_heading_along(path, rp)]  # its nearest place, any stretch
            if math.hypot(at[0] - rp.s_m, at[1] - rp.d_m) > TOUCH_UP_STAY_M:
                leg = None
        if leg is None:  # the old leg goes on; tried again once they move on from here
            self._touch_up = (found, others)
            self._touch_up_tried = moved
            return False
        self.touch_up_replans += 1
        log.info(
            "pass %d's touch-up planned again: its obstacle is remembered %.2f m from where it was",
            i + 1,
            drift,
        )
        self._enter_turn(i + 1, started_s, leg)
        self._turn_i = -1  # the robot's place on the new leg, found as a resumed turn's
        self._resume_fraction = fraction
        return True

    def _turn_errors(self, rp) -> tuple[float, float] | None:
        """The offset from the turn's path at the nearest point (left positive) and the
        heading error from it; None on a zero-length step (a pivot's). Kept: the largest
        offset, whichever law follows the turn."""
        path, i = self._turn_sd, self._turn_i
        j = min(i, len(path) - 2)
        tx, ty = path[j + 1] - path[j]
        norm = math.hypot(tx, ty)
        if norm < 1e-9:
            return None
        tx, ty = tx / norm, ty / norm
        ex, ey = rp.s_m - path[i, 0], rp.d_m - path[i, 1]
        e_d = tx * ey - ty * ex
        self.turn_tracking_max_m = max(self.turn_tracking_max_m, abs(e_d))
        return e_d, math.remainder(rp.heading_rad - math.atan2(ty, tx), 2 * math.pi)

    def _turn_curvature(self, errors: tuple[float, float] | None) -> float | None:
        """The turn's curvature at the nearest point and the feedback on its errors. None
        beyond TURN_LAW_MAX_OFFSET_M or TURN_LAW_MAX_HEADING_RAD off the path (after a pose
        reset, a resume off it): the linear law would swing the robot round there."""
        k = float(self._turn_k[self._turn_i])
        if errors is None:
            return k
        e_d, e_h = errors
        if abs(e_d) > TURN_LAW_MAX_OFFSET_M or abs(e_h) > TURN_LAW_MAX_HEADING_RAD:
            return None
        return k - TURN_GAIN_D_PER_M2 * e_d - TURN_GAIN_H_PER_M * math.sin(e_h)

    def _aligned(self, rp) -> bool:
        m = self.cfg.mission
        return abs(rp.d_m) <= m.align_lateral_m and abs(rp.heading_rad) <= math.radians(
            m.align_heading_deg
        )

    def _hand_over(self, rp, now: float) -> None:
        lateral, heading = abs(rp.d_m), abs(rp.heading_rad)
        self.handover_errors.append((lateral, math.degrees(heading)))
        if not self._aligned(rp):
            self.handovers_misaligned += 1
            log.warning(
                "turn to pass %d ends %.2f m off the pass line, %.1f deg off its heading",
                self.leg.index + 1,
                lateral,
                math.degrees(heading),
            )
        if self.leg.started_s is not None:  # a resumed turn's time is not known whole
            times = self.touch_up_times_s if self._touch_up else self.turn_times_s
            times.append(now - self.leg.started_s)
        self._touch_up = None
        self.leg = Leg("pass", self.leg.index)
        self._driven_sd = []
        self._nav = self._pass_navigator(self.leg.index)
        self._turn_sd = None


def _nearest_heading_along(path: np.ndarray, rp, fraction: float | None = None) -> int:
    """The point of ``path`` (row frame) nearest the robot among those whose direction is
    within 90 degrees of its heading (a touch-up drives its line both ways), else the
    nearest. Where several stretches pass as near (within RESUME_SAME_M: a touch-up's exit
    and the planned turn's start the same), the one nearest ``fraction`` of the way along
    (the record's ``turn_fraction``)."""
    d = np.diff(path, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    heading = np.append(heading, heading[-1])
    dist = np.hypot(path[:, 0] - rp.s_m, path[:, 1] - rp.d_m)
    off = np.abs(np.remainder(heading - rp.heading_rad + np.pi, 2 * np.pi) - np.pi)
    along = off <= np.pi / 2.0
    if along.any():
        dist = np.where(along, dist, np.inf)
    best = int(np.argmin(dist))
    if fraction is None:
        return best
    near = np.flatnonzero(dist <= dist[best] + RESUME_SAME_M)
    want = float(fraction) * (len(path) - 1)
    return int(near[np.argmin(np.abs(near - want))])

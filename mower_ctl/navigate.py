"""The navigation stage: the mission's row passes, the planner's field and the path tracker.

A mission is a list of row passes (``mission.passes``); the controller drives one after the
other along +s. The planner's field (control.ReferencePlanner over the paper's APF) is rebuilt
at the replan period around the remembered obstacles, people inflated by the clearance the
robot keeps from them; each tick the rollout from the fused pose is the reference, pure
pursuit and the motion limiter turn it into wheel speeds (:class:`Tracking`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from mower_base.messages import Pose2D
from mower_base.params import ConfigError
from mower_base.scenario import World
from mower_ctl.config import Config
from mower_ctl.control import (
    MotionLimiter,
    ReferencePlanner,
    RowPose,
    approach_speed_mps,
    pure_pursuit_curvature,
)
from mower_ctl.frame import Progress, Seen, Tracking
from mower_ctl.geo import LocalFrame, RowFrame, enu_to_vehicle_xy
from mower_ctl.safety import Decision, State

log = logging.getLogger(__name__)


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


def row_pose(rows: RowFrame, p: Pose2D) -> RowPose:
    s, d = rows.to_row(p.x_m, p.y_m)
    return RowPose(s, d, rows.yaw_to_row(p.yaw_rad))


@dataclass(frozen=True, slots=True)
class DetourLane:
    """The lane about a pass between its trunks' faces, in the pass's frame: its width and
    where its centre line is (a pass near a trunk line plans in a corridor mirrored about the
    pass line, narrower than the lane; a pass blocked in that corridor goes round the obstacle
    in the lane)."""

    width_m: float
    centre_d_m: float


class Navigator:
    RETURN_TICKS = 25  # a detour ends once the corridor's rollout is clear this long (0.5 s)

    def __init__(
        self,
        cfg: Config,
        rows: RowFrame,
        row_width_m: float,
        passes: tuple[Pass, ...],
        detour: DetourLane | None = None,
        label: str | None = None,
    ):
        """``label``: how the log names the pass (a block's pass has its own number)."""
        self.cfg = cfg
        self.label = label
        self.rows = rows
        self.row_width_m = row_width_m
        self.passes = passes
        self.detour = detour
        self.detours = 0  # passes whose corridor was blocked and went round in the lane
        self._corridor = ReferencePlanner(
            cfg.control, cfg.planner[cfg.control.planner_set], row_width_m
        )
        self.planner = self._corridor
        self._planner_width_m = row_width_m
        self._clear_ticks = 0  # ticks in a row the corridor's rollout was clear (detouring)
        self.limiter = MotionLimiter(cfg.control, cfg.drives.track_width_m)
        self.pass_index = 0
        self.mission_done = False
        self.row_end_mismatch: str | None = None  # a block's map disagrees (mission/drive.py)
        self.reference_sd: np.ndarray | None = None  # the last rollout, row frame
        self._lengths_m = [max(0.0, p.end[0] - p.start[0]) for p in passes]

    def restart(self) -> None:
        """The mission from its first pass (a start after an abort or a completed mission)."""
        self.pass_index = 0
        self.mission_done = False
        self.reference_sd = None
        self._leave_detour()
        self.planner.forget()  # rebuilt for the first pass at the next replan

    def progress(self, pose: Pose2D | None) -> Progress | None:
        """Metres done and left along the passes (a pass counts from its start's s)."""
        if pose is None:
            return None
        total = sum(self._lengths_m)
        if self.mission_done:
            return Progress(len(self.passes) - 1, len(self.passes), total, 0.0)
        i = self.pass_index
        s, _ = self.rows.to_row(pose.x_m, pose.y_m)
        here = min(max(s - self.passes[i].start[0], 0.0), self._lengths_m[i])
        done = sum(self._lengths_m[:i]) + here
        return Progress(i, len(self.passes), done, total - done)

    def replan(self, pose: Pose2D | None, seen: Seen | None, now: float) -> bool:
        """Rebuild the field around the remembered obstacles; False when there is none to
        build (no pose, the mission done, or past the pass's end)."""
        if pose is None or self.mission_done or seen is None:
            return False
        s, _ = self.rows.to_row(pose.x_m, pose.y_m)
        goal = self.passes[self.pass_index].end
        if s >= goal[0]:  # past the pass's end (control ends it when running): no window
            return False
        obstacles, radii = self._in_lane(seen, self.planner.centre_d_m, self._planner_width_m)
        self.planner.update(goal, obstacles, radii, s, now)
        return True

    def track(
        self, pose: Pose2D | None, seen: Seen | None, previous: Decision, dt: float, now: float
    ) -> Tracking:
        """The rollout from the pose (also while not running: the supervisor judges the path
        the robot would take) and, while running, the wheel speeds that follow it."""
        left = right = 0.0
        running = previous.state is State.RUNNING
        complete_now = False
        if pose is not None and self.planner.field is not None and not self.mission_done:
            rp = row_pose(self.rows, pose)
            goal = self.passes[self.pass_index].end
            to_goal = math.hypot(goal[0] - rp.s_m, goal[1] - rp.d_m)
            control = self.cfg.control
            if running and (to_goal <= control.goal_tolerance_m or rp.s_m >= goal[0]):
                complete_now = self._next_pass(pose, seen, now)
            else:
                ref = self._reference(rp, pose, seen, now)
                self.reference_sd = ref
                if running:
                    k = pure_pursuit_curvature(ref, rp, control.pursuit_m)
                    v_want = min(
                        control.cruise_mps * previous.speed_scale,
                        approach_speed_mps(control, to_goal),
                    )
                    m = self.limiter.step(v_want, k, dt)
                    left, right = self.limiter.wheels(m)
        if not running:
            self.limiter.reset()
        return Tracking(
            wanted_mps=(left, right),
            reference_sd=self.reference_sd,
            pass_index=self.pass_index,
            mission_done=self.mission_done,
            mission_complete_now=complete_now,
            progress=self.progress(pose),
            blocked=self.planner.blocked,
        )

    def _reference(self, rp: RowPose, pose: Pose2D, seen: Seen | None, now: float) -> np.ndarray:
        """The rollout to follow: the corridor's; the lane's once the corridor is blocked (or
        the robot is outside it, a block resumed mid-detour), until the robot stands in the
        corridor's free space again and its rollout has been clear for ``RETURN_TICKS`` ticks
        in a row."""
        if self.planner is self._corridor:
            ref = self._corridor.reference(rp)
            outside = self._corridor.reason == "boundary_collision" and len(ref) <= 3
            if (self._corridor.blocked or outside) and self._take_detour(pose, seen, now):
                return self.planner.reference(rp)
            return ref
        lane_ref = self.planner.reference(rp)
        if seen is not None and self._update_corridor(pose, seen, now):
            ref = self._corridor.reference(rp)
            clear = (
                not self._corridor.blocked
                and self._corridor.reason != "boundary_collision"
                and self._corridor.free_at(rp)  # past the obstacle, not still beside it
            )
            self._clear_ticks = self._clear_ticks + 1 if clear else 0
            if self._clear_ticks >= self.RETURN_TICKS:
                self._leave_detour()
                log.info("%s: back in its corridor", self.label or "row pass")
                return ref
        return lane_ref

    def _update_corridor(self, pose: Pose2D, seen: Seen, now: float) -> bool:
        """Keep the corridor's field current while the lane's drives (False: none to build)."""
        s, _ = self.rows.to_row(pose.x_m, pose.y_m)
        goal = self.passes[self.pass_index].end
        if s >= goal[0]:
            return False
        self._corridor.update(goal, *self._in_lane(seen, 0.0, self.row_width_m), s, now)
        return self._corridor.field is not None

    def _in_lane(self, seen: Seen, centre_d_m: float, width_m: float):
        """The remembered obstacles within a lane (centre, width), people grown by the
        clearance the robot must keep from them: (centres, radii)."""
        sd = seen.obstacles_sd
        lane = np.abs(sd[:, 1] - centre_d_m) < width_m / 2.0 if len(sd) else np.zeros(0, bool)
        radii = seen.radii_m + np.where(seen.persons, self.cfg.safety.person_clearance_m, 0.0)
        return sd[lane], radii[lane]

    def _take_detour(self, pose: Pose2D, seen: Seen | None, now: float) -> bool:
        """The pass's corridor is blocked: plan on in its lane (True when that field is
        built)."""
        if self.detour is None or self.planner is not self._corridor or seen is None:
            return False
        d = self.detour
        self.planner = ReferencePlanner(
            self.cfg.control,
            self.cfg.planner[self.cfg.control.planner_set],
            d.width_m,
            centre_d_m=d.centre_d_m,
        )
        self._planner_width_m = d.width_m
        self._clear_ticks = 0
        if not self.replan(pose, seen, now):
            self._leave_detour()
            return False
        self.detours += 1
        s, _ = self.rows.to_row(pose.x_m, pose.y_m)
        log.info(
            "%s: its corridor is blocked at s = %.1f m; round it in the lane",
            self.label or f"row pass {self.pass_index + 1}",
            s,
        )
        return True

    def _leave_detour(self) -> None:
        self.planner, self._planner_width_m = self._corridor, self.row_width_m

    def _next_pass(self, pose: Pose2D, seen: Seen | None, now: float) -> bool:
        """The next pass (its field built at once); True when the last one just ended."""
        if self.pass_index + 1 < len(self.passes):
            self.pass_index += 1
            self._leave_detour()
            self.replan(pose, seen, now)
            log.info("row pass %d of %d", self.pass_index + 1, len(self.passes))
            return False
        self.mission_done = True
        return True


ZONES_FOLLOW_PATH = frozenset({State.RUNNING, State.PAUSED})


def reference_vehicle(
    reference_sd: np.ndarray | None, pose: Pose2D | None, rows: RowFrame
) -> np.ndarray | None:
    """A rollout (row frame) in the vehicle frame, starting at the vehicle; None without one."""
    if reference_sd is None or len(reference_sd) < 2 or pose is None:
        return None
    xy = enu_to_vehicle_xy(rows.to_enu_array(reference_sd), pose.x_m, pose.y_m, pose.yaw_rad)
    return np.vstack([[0.0, 0.0], xy])


def zone_path(
    state: State, reference_sd: np.ndarray | None, pose: Pose2D | None, rows: RowFrame
) -> np.ndarray | None:
    """The path the safety zones follow (vehicle frame): the last rollout while the robot is
    on its pass (``ZONES_FOLLOW_PATH``: running, and paused, from which it resumes along that
    path), else None: straight ahead. Straight ahead while paused, an obstacle beside a curved
    path left the zone as the robot stopped and entered it as it went on: a stop and a start
    every resume delay, creeping forward."""
    if state not in ZONES_FOLLOW_PATH:
        return None
    return reference_vehicle(reference_sd, pose, rows)

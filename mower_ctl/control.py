"""Path tracking: planner reference -> (v, omega) -> wheel speeds with limits. Pure.

Every tick the planner's heading function is rolled out ``lookahead_m`` ahead of the fused
pose (row frame), pure pursuit turns that reference into a curvature, and skid-steer
kinematics with speed, acceleration and yaw-rate limits turn (v, omega) into wheel speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_ctl.config.control import ControlConfig
from mower_ctl.config.planner import ApfParams
from mower_ctl.planning.apf import FieldPlanner


@dataclass(frozen=True, slots=True)
class RowPose:
    s_m: float
    d_m: float
    heading_rad: float  # from +s, counter-clockwise


@dataclass(frozen=True, slots=True)
class Motion:
    v_mps: float
    omega_radps: float


def inflate(radii_m: np.ndarray, inflation_m: float) -> np.ndarray:
    """Obstacles go to the planner inflated (configuration space), by
    ``control.obstacle_inflation_m``: the robot's half width and a margin."""
    return np.asarray(radii_m, float) + inflation_m


def planner_lane_width_m(row_width_m: float, half_width_m: float) -> float:
    """The lane the robot's centre may use: the rows move in by the half width too."""
    return row_width_m - 2.0 * half_width_m


class ReferencePlanner:
    """Holds the field for the current obstacles; rolls it out from each pose.

    The field (for improved-plus: its navigation grid, ~10 ms) is rebuilt only when it would
    differ: a new goal, an obstacle that appeared, vanished or moved by more than
    ``MOVED_M`` (perception jitters by centimetres between scans; compared with the obstacles
    of the last build, so a slow drift adds up), the robot nearing either end of the grid
    window (ahead, or back behind its start after a pose reset), or ``MAX_AGE_S`` since the
    last build (a backstop only: an unchanged field rebuilt is the same field, and each
    build of the navigation grid costs tens of milliseconds).
    """

    MOVED_M = 0.1
    MAX_AGE_S = 5.0
    WINDOW_BEHIND_M = 2.0
    WINDOW_MARGIN_M = 3.0

    def __init__(
        self,
        cfg: ControlConfig,
        params: ApfParams,
        row_width_m: float,
        centre_d_m: float = 0.0,
    ):
        """``centre_d_m``: where the lane's centre line is in the frame (a detour's lane is
        the real one, off the pass line); the field is built and rolled out about it."""
        self.cfg = cfg
        self.params = params
        self.lane_m = planner_lane_width_m(row_width_m, cfg.half_width_m)
        self.centre_d_m = float(centre_d_m)
        self.field: FieldPlanner | None = None
        self.goal: tuple[float, float] | None = None
        self.builds = 0
        self.blocked = False  # the last rollout found no way past an obstacle near ahead
        self.reason = ""  # the last rollout's end (planning.apf.REASONS)
        self._built: tuple[np.ndarray, np.ndarray, float, float] | None = None

    def forget(self) -> None:
        """No field until the next update builds one (a mission begun again)."""
        self.field, self.goal, self._built = None, None, None
        self.blocked, self.reason = False, ""

    def _stale(
        self, goal, obstacles: np.ndarray, radii: np.ndarray, s_now: float, now_s: float
    ) -> bool:
        if self._built is None or goal != self.goal:
            return True
        obs0, rad0, s0, t0 = self._built
        if now_s - t0 >= self.MAX_AGE_S or s_now - s0 > self.WINDOW_MARGIN_M:
            return True
        if s0 - s_now > self.WINDOW_BEHIND_M / 2.0:
            return True
        if len(obs0) != len(obstacles):
            return True
        if len(obstacles) == 0:
            return False
        # every obstacle has a counterpart within MOVED_M (and a similar radius)
        dist = np.hypot(*(obstacles[:, None, :] - obs0[None, :, :]).transpose(2, 0, 1))
        j = dist.argmin(axis=1)
        return bool(
            np.any(dist[np.arange(len(j)), j] > self.MOVED_M)
            or np.any(np.abs(radii - rad0[j]) > self.MOVED_M)
        )

    def update(
        self,
        goal: tuple[float, float],
        obstacles: np.ndarray,
        radii: np.ndarray,
        s_now: float,
        now_s: float = 0.0,
    ) -> bool:
        """Rebuild the field if it changed; True when rebuilt."""
        obstacles = np.asarray(obstacles, float).reshape(-1, 2)
        radii = np.asarray(radii, float).reshape(-1)
        if not self._stale(goal, obstacles, radii, s_now, now_s):
            return False
        ahead = max(self.cfg.horizon_m, self.cfg.lookahead_m + self.WINDOW_MARGIN_M + 1.0)
        window = (s_now - self.WINDOW_BEHIND_M, min(s_now + ahead, goal[0] + 1.0))
        self.goal = goal
        c = self.centre_d_m
        self.field = FieldPlanner(
            self.cfg.method,
            self.params,
            self.lane_m,
            (goal[0], goal[1] - c),
            obstacles - np.array([0.0, c]),
            inflate(radii, self.cfg.obstacle_inflation_m),
            s_range=window,
        )
        self._built = (obstacles, radii, s_now, now_s)
        self.builds += 1
        return True

    def free_at(self, pose: RowPose) -> bool:
        """Whether the pose stands in free space with a way to the goal: for improved-plus a
        free and reachable cell of its grid (the hard clearance kept from every obstacle),
        else outside every inflated obstacle."""
        assert self.field is not None, "update() first"
        p = np.array([pose.s_m, pose.d_m - self.centre_d_m])
        nav = self.field.nav
        if nav is not None:
            i, j = nav.grid.index(p)
            return bool(nav.free[i, j] and nav.reachable[i, j])
        f = self.field
        if not len(f.obstacles):
            return True
        return bool(np.all(np.hypot(*(f.obstacles - p).T) >= f.radii))

    def reference(self, pose: RowPose) -> np.ndarray:
        """The rollout (N, 2) from the pose, at most ``lookahead_m`` long; ``blocked`` says
        whether the way is blocked near ahead: it ran into an (inflated) obstacle, or crosses
        free space the navigation grid has no way to the goal from, which ends within
        ``lookahead_m``."""
        assert self.field is not None, "update() first"
        steps = max(2, int(math.ceil(self.cfg.lookahead_m / self.params.step_m)))
        c = self.centre_d_m
        ro = self.field.rollout(
            np.array([pose.s_m, pose.d_m - c]),
            steps,
            heading0_rad=pose.heading_rad,
            stop_at_goal=True,
            check_stall=False,
        )
        nav = self.field.nav  # improved-plus: its grid knows when free space is cut off
        self.reason = ro.reason
        self.blocked = ro.reason == "collision" or (
            nav is not None and nav.cut_off(ro.path, self.cfg.lookahead_m)
        )
        return ro.path + np.array([0.0, c]) if c else ro.path


def pure_pursuit_curvature(path: np.ndarray, pose: RowPose, lookahead_m: float) -> float:
    """Curvature toward the first path point at least ``lookahead_m`` away (or the last)."""
    if len(path) < 2:
        return 0.0
    rel = path - np.array([pose.s_m, pose.d_m])
    dist = np.hypot(rel[:, 0], rel[:, 1])
    far = np.flatnonzero(dist >= lookahead_m)
    k = int(far[0]) if len(far) else len(path) - 1
    ds, dd = rel[k]
    L = max(float(dist[k]), 1e-6)
    alpha = math.atan2(dd, ds) - pose.heading_rad
    return 2.0 * math.sin(alpha) / L


class MotionLimiter:
    """Speed, acceleration and yaw-rate limits between ticks; wheel-speed saturation."""

    def __init__(self, cfg: ControlConfig, track_width_m: float):
        self.cfg = cfg
        self.track_m = track_width_m
        self.v_mps = 0.0

    def reset(self) -> None:
        self.v_mps = 0.0

    def step(self, v_want_mps: float, curvature: float, dt_s: float) -> Motion:
        c = self.cfg
        v_want = min(max(v_want_mps, 0.0), c.cruise_mps)
        dv_up, dv_down = c.accel_mps2 * dt_s, c.decel_mps2 * dt_s
        v = (
            min(v_want, self.v_mps + dv_up)
            if v_want >= self.v_mps
            else max(v_want, self.v_mps - dv_down)
        )
        omega = v * curvature
        if abs(omega) > c.max_yaw_rate_radps:  # keep the curvature: slow down instead
            omega = math.copysign(c.max_yaw_rate_radps, omega)
            v = abs(omega / curvature) if curvature else v
        self.v_mps = v
        return Motion(v, omega)

    def wheels(self, m: Motion) -> tuple[float, float]:
        """Skid-steer kinematics with the effective track width, saturated per wheel."""
        half = 0.5 * self.track_m * m.omega_radps
        left, right = m.v_mps - half, m.v_mps + half
        peak = max(abs(left), abs(right))
        if peak > self.cfg.max_wheel_mps:
            k = self.cfg.max_wheel_mps / peak
            left, right = left * k, right * k
        return left, right


def approach_speed_mps(cfg: ControlConfig, dist_to_goal_m: float) -> float:
    """The speed from which the vehicle can still stop at the goal (v^2 = 2 a d)."""
    return math.sqrt(2.0 * cfg.decel_mps2 * 0.5 * max(dist_to_goal_m - cfg.goal_tolerance_m, 0.0))


def corridor_polygon(
    path_xy: np.ndarray, start_m: float, end_m: float, half_width_m: float
) -> np.ndarray:
    """The band of ``half_width_m`` around the stretch [start_m, end_m] of arc length of a
    path (vehicle frame, (N, 2)): the ground the vehicle will sweep. Returns the polygon's
    vertices, left side forward then right side back. A path shorter than ``end_m`` is
    extended straight along its last direction."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) < 2:
        p = np.array([[0.0, 0.0], [1.0, 0.0]])
    seg = np.diff(p, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    keep = seglen > 1e-9
    p = np.vstack([p[:1], p[1:][keep]])
    seg, seglen = seg[keep], seglen[keep]
    if len(seg) == 0:
        p, seg, seglen = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[1.0, 0.0]]), np.ones(1)
    arc = np.concatenate([[0.0], np.cumsum(seglen)])
    if arc[-1] < end_m:  # extend straight
        u = seg[-1] / seglen[-1]
        p = np.vstack([p, p[-1] + u * (end_m - arc[-1])])
        arc = np.append(arc, end_m)
    samples = np.linspace(start_m, end_m, max(3, int((end_m - start_m) / 0.1) + 1))
    x = np.interp(samples, arc, p[:, 0])
    y = np.interp(samples, arc, p[:, 1])
    tx, ty = _differences(x), _differences(y)
    n = np.hypot(tx, ty)
    n[n == 0] = 1.0
    nx, ny = -ty / n, tx / n
    k = len(x)
    out = np.empty((2 * k, 2))
    out[:k, 0] = x + half_width_m * nx  # left side forward
    out[:k, 1] = y + half_width_m * ny
    out[k:, 0] = (x - half_width_m * nx)[::-1]  # right side back
    out[k:, 1] = (y - half_width_m * ny)[::-1]
    return out


def _differences(f: np.ndarray) -> np.ndarray:
    """``np.gradient(f)`` of a 1-D array of at least 2 samples (central inside, one-sided
    at the ends), without its general-case overhead."""
    g = np.empty_like(f)
    g[1:-1] = (f[2:] - f[:-2]) / 2.0
    g[0] = f[1] - f[0]
    g[-1] = f[-1] - f[-2]
    return g

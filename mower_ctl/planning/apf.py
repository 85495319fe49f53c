"""Artificial potential field planners: the paper's improved APF, Khatib's, and improved-plus.

Methods (by these names):

``improved``
    The paper's method, as docs/planner.md reads it: capped attraction with the distance factor
    (eq. 1-2), elliptic repulsion scopes with the goal-distance factor (eq. 3-6), the tree-row
    boundary field (eq. 7), heading atan2 of the total force (eq. 8) and fixed steps
    (eq. 14-15). Every ambiguous choice is a field of :class:`ApfParams`.
``traditional``
    Khatib (1986): quadratic attraction, circular repulsion of radius rho0, no boundary field.
``traditional-m1``
    Khatib's repulsion times the goal-distance factor rho_g^m (Ge and Cui), m = 1.
``improved-plus``
    Our improvement on the paper. Running the paper's field shows three faults (docs/planner.md):
    local minima in front of obstacle groups, heading kinks where a repulsion scope is
    entered (F_rep1 jumps at the ellipse edge), and a boundary valley that is centred on the
    lane instead of the goal. improved-plus keeps the paper's idea (one scalar potential
    whose descent is the path, attraction toward the goal, repulsion around obstacles, a
    valley between the tree rows) but builds that potential so none of the faults can occur:

    1. *No local minima.* The potential is a navigation function: the geodesic distance to
       the goal through the lane (Barraquand and Latombe's numerical potential field),
       computed on a grid (``plus_grid_m``) by Dijkstra. Its only minimum is the goal, so the
       descent cannot stall while a path exists.
    2. *Repulsion and the row field as costs, continuous at their edges.* Instead of forces
       that jump on entering a scope, each cell's travel cost rises smoothly (quadratically
       from 1) within ``plus_margin_m`` beyond the hard clearance of an obstacle and within
       ``plus_row_margin_m`` beyond the hard distance from a row. Cells closer than the hard
       clearance (obstacle radius + 0.2 m, rows 0.2 m) are not free at all (but for the
       goal's own cell, which is always free).
    3. *The valley follows the goal.* No lateral term pulls toward the lane centre, so a goal
       off the centre line is reached. The grid's metric (``navgrid.grid_distance_m``) makes
       the geodesic distance rise by sqrt(5) - 2 = 0.236 m per metre off the goal's line
       along the row, so a robot pushed off that line (by an obstacle, or by a heading error
       its drives cannot correct) is led back to it at up to 14 degrees; the controller's
       window on a long row, short of the goal, has the same field as a grid reaching it.
    4. *Bounded turning.* The descent direction is toward the cell of the largest drop per
       metre on a circle of look-ahead radius around the robot (robust on the ridges behind
       obstacles, where a gradient is undefined; within the look-ahead of the goal, straight
       at the goal), and the heading may change by at most ``step / plus_min_turn_radius_m``
       per step (from the second step of a rollout that starts without a heading): the
       vehicle's smallest comfortable turning radius, a kinematic fact, bounds omega_max by
       construction.

Pure numpy/scipy: no I/O. ``FieldPlanner.heading`` is the single-step heading function the
controller calls every tick; :func:`plan` rolls it out from start to goal.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mower_base.messages import PlanResult
from mower_ctl.config.planner import PLUS_HARD_CLEARANCE_M, PLUS_ROW_HARD_M, ApfParams
from mower_ctl.planning import evaluation as ev
from mower_ctl.planning import fields
from mower_ctl.planning.navgrid import NavigationFunction, NavParams

METHODS = ("improved", "traditional", "traditional-m1", "improved-plus")
REASONS = ("success", "collision", "boundary_collision", "local_minimum", "max_steps")

PLUS_LOOKAHEAD_M = 0.4  # radius of the descent circle


@dataclass(frozen=True, slots=True)
class Rollout:
    path: np.ndarray  # (N, 2)
    reason: str


class FieldPlanner:
    """One method's field for a lane, a goal and a set of obstacles (row frame).

    Build one per obstacle update; call :meth:`heading` per tick or :meth:`rollout`.
    ``s_range`` bounds the navigation grid of improved-plus (defaults around the goal).
    """

    def __init__(
        self,
        method: str,
        params: ApfParams,
        width_m: float,
        goal: tuple[float, float] | np.ndarray,
        obstacles: np.ndarray | None = None,
        radii: np.ndarray | None = None,
        s_range: tuple[float, float] | None = None,
    ):
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; allowed: {', '.join(METHODS)}")
        self.method = method
        self.p = params
        self.width_m = float(width_m)
        self.goal = np.asarray(goal, dtype=float).reshape(2)
        self._gs, self._gd = float(self.goal[0]), float(self.goal[1])
        obs = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, float).reshape(-1, 2)
        radii = np.full(len(obs), 0.1) if radii is None else np.asarray(radii, float).reshape(-1)
        order = np.lexsort((obs[:, 1], obs[:, 0]))  # by s, then d: as ObstacleWindow sorts
        self.obstacles, self.radii = obs[order], radii[order]
        self._window = fields.ObstacleWindow(self.obstacles.tolist())
        self._radius_list = self.radii.tolist()
        self._max_radius = float(self.radii.max()) if len(self.radii) else 0.0
        self.edge_v = (
            params.edge_v if params.edge_v is not None else fields.edge_v_continuous(self.width_m)
        )
        # how far along s an obstacle can act: its ellipse or circle semi-axis
        self._reach = params.rho0_m
        self.nav: NavigationFunction | None = None
        self._turn_limit_rad = params.step_m / params.plus_min_turn_radius_m  # per step
        if method == "improved-plus":
            lo, hi = s_range if s_range is not None else (self._gs - 25.0, self._gs + 2.0)
            if lo <= self._gs <= hi:  # room beyond the goal, for the descent circle
                lo, hi = min(lo, self._gs - 1.0), max(hi, self._gs + 1.0)
            p = params
            self.nav = NavigationFunction(
                self.goal,
                self.obstacles,
                self.radii,
                self.width_m,
                (lo, hi),
                NavParams(
                    hard_clearance_m=PLUS_HARD_CLEARANCE_M,
                    soft_clearance_m=PLUS_HARD_CLEARANCE_M + p.plus_margin_m,
                    row_hard_m=PLUS_ROW_HARD_M,
                    row_soft_m=PLUS_ROW_HARD_M + p.plus_row_margin_m,
                    cell_m=p.plus_grid_m,
                    lookahead_m=max(p.step_m, PLUS_LOOKAHEAD_M),
                ),
            )
            self._plus_heading = plus_heading(self.nav.descent_fn, self._turn_limit_rad)

    # ------------------------------------------------------------ fields

    def terms(self, s: float, d: float) -> dict[str, tuple[float, float, float]]:
        """Each force term and its potential at (s, d): name -> (F_s, F_d, U)."""
        p, gs, gd = self.p, self._gs, self._gd
        near = self._window.near(s, self._reach)
        if self.method == "improved":
            f1s, f1d, f2s, f2d, u = fields.repulsion_elliptic(
                s, d, near, gs, gd, p.eta_rep, p.rho0_m, p.rho1, p.robot_radius_m
            )
            fe, ue = fields.boundary_field(d, p.eta_edge, self.width_m, self.edge_v)
            return {
                "attraction": fields.attraction_capped(s, d, gs, gd, p.k_att, p.d_star_m),
                "repulsion": (f1s + f2s, f1d + f2d, u),
                "boundary": (0.0, fe, ue),
            }
        if self.method == "traditional":
            return {
                "attraction": fields.attraction_quadratic(s, d, gs, gd, p.k_att),
                "repulsion": fields.repulsion_khatib(s, d, near, p.eta_rep, p.rho0_m),
            }
        if self.method == "traditional-m1":
            return {
                "attraction": fields.attraction_quadratic(s, d, gs, gd, p.k_att),
                "repulsion": fields.repulsion_goal_factor(
                    s, d, near, gs, gd, p.eta_rep, p.rho0_m, p.traditional_exponent
                ),
            }
        assert self.nav is not None
        u = p.k_att * float(self.nav.value(np.array([[s, d]]))[0])
        return {"navigation": (math.nan, math.nan, u)}

    def force(self, s: float, d: float) -> tuple[float, float]:
        """Total force, eq. (8), at (s, d) (improved-plus has a flow, not a force)."""
        fs = fd = 0.0
        for a, b, _ in self.terms(s, d).values():
            fs += a
            fd += b
        return fs, fd

    def heading(self, s: float, d: float, prev_heading_rad: float | None = None) -> float:
        """The planner's heading at (s, d), radians from +s: theta of eq. (8), (14)-(15)."""
        if self.nav is None:
            fs, fd = self.force(s, d)
            return math.atan2(fd, fs)
        return self._plus_heading(s, d, prev_heading_rad)

    def _hits(self, s0: float, d0: float, s1: float, d1: float) -> bool:
        """Does the step (s0, d0) -> (s1, d1) touch an obstacle disc?"""
        w = self._window
        lo = bisect_left(w._s, min(s0, s1) - self._max_radius)
        hi = bisect_right(w._s, max(s0, s1) + self._max_radius)
        ds, dd = s1 - s0, d1 - d0
        L2 = ds * ds + dd * dd or 1e-18
        for k in range(lo, hi):
            cs, cd = w.centres[k]
            t = min(1.0, max(0.0, ((cs - s0) * ds + (cd - d0) * dd) / L2))
            if math.hypot(cs - s0 - t * ds, cd - d0 - t * dd) < self._radius_list[k]:
                return True
        return False

    # ------------------------------------------------------------ rollout

    def rollout(
        self,
        start: np.ndarray,
        max_steps: int,
        heading0_rad: float | None = None,
        stop_at_goal: bool = True,
        check_stall: bool = True,
    ) -> Rollout:
        """Step the field from ``start`` (eq. 14-15) until the goal, a failure or max_steps."""
        p = self.p
        l = p.step_m
        half = self.width_m / 2.0
        gs, gd = self._gs, self._gd
        tol = p.goal_tolerance_m
        heading = self.heading if self.nav is None else self._plus_heading
        hits, cos, sin, hypot = self._hits, math.cos, math.sin, math.hypot
        obstacles = bool(self._radius_list)
        s, d = float(start[0]), float(start[1])
        path = [(s, d)]
        best = [hypot(s - gs, d - gd)]  # closest approach to the goal so far (stall check)
        W = p.stall_window_steps
        need = p.stall_min_progress * W * l
        theta = heading0_rad
        reason = "max_steps"
        for i in range(1, max_steps + 1):
            theta = heading(s, d, theta)
            sn, dn = s + l * cos(theta), d + l * sin(theta)
            path.append((sn, dn))
            if obstacles and hits(s, d, sn, dn):
                reason = "collision"
                break
            if abs(dn) >= half:
                reason = "boundary_collision"
                break
            s, d = sn, dn
            rho_g = hypot(s - gs, d - gd)
            if check_stall:
                best.append(min(best[-1], rho_g))
            if stop_at_goal and rho_g <= tol:
                reason = "success"
                break
            if check_stall and i >= W and best[i - W] - best[i] < need:
                reason = "local_minimum"
                break
        return Rollout(np.array(path), reason)


def plus_heading(
    descent: Callable[[float, float], tuple[float, float]], limit_rad: float
) -> Callable[[float, float, float | None], float]:
    """improved-plus's heading at (s, d): the navigation function's descent, then the turn
    limit of ``limit_rad`` a step from the previous heading (None: no limit)."""
    atan2, pi, tau = math.atan2, math.pi, 2 * math.pi

    def heading(s: float, d: float, prev_heading_rad: float | None = None) -> float:
        vs, vd = descent(s, d)
        want = atan2(vd, vs)
        if prev_heading_rad is None:
            return want
        delta = (want - prev_heading_rad + pi) % tau - pi
        return prev_heading_rad + max(-limit_rad, min(limit_rad, delta))

    return heading


def max_steps_for(params: ApfParams, start: np.ndarray, goal: np.ndarray) -> int:
    return int(math.ceil(params.max_length_factor * math.dist(start, goal) / params.step_m)) + 50


PLAN_MARGIN_M = 2.0  # the navigation grid reaches this far behind the start and beyond the goal


def plan(
    method: str,
    params: ApfParams,
    width_m: float,
    start: tuple[float, float] | np.ndarray,
    goal: tuple[float, float] | np.ndarray,
    obstacles: np.ndarray | None = None,
    radii: np.ndarray | None = None,
    window_m: float | None = None,
) -> PlanResult:
    """Plan from start to goal with one method and evaluate it with the paper's model.

    ``window_m``: a lane longer than this (improved-plus) is planned in windows of it that
    move with the rollout, half a window at a time, as the controller does: memory and time
    bounded by the window, not the lane (one grid of a 950 m lane: 0.56 GB). A window short
    of the goal has the field of a grid reaching it (navgrid), so the path is the same where
    what lies beyond each window's end does not bend the geodesics in its first half."""
    start = np.asarray(start, float).reshape(2)
    goal = np.asarray(goal, float).reshape(2)
    max_steps = max_steps_for(params, start, goal)
    if method != "improved-plus" or window_m is None or abs(goal[0] - start[0]) <= window_m:
        lo = min(start[0], goal[0]) - PLAN_MARGIN_M
        hi = max(start[0], goal[0]) + PLAN_MARGIN_M
        fp = FieldPlanner(method, params, width_m, goal, obstacles, radii, s_range=(lo, hi))
        ro = fp.rollout(start, max_steps)
        return evaluate(method, ro.path, ro.reason, fp.obstacles)
    ahead = 1.0 if goal[0] > start[0] else -1.0
    piece_steps = max(1, int(0.5 * window_m / params.step_m))
    pieces, here, theta = [start[None, :]], start, None
    while True:
        near, far = here[0] - ahead * PLAN_MARGIN_M, here[0] + ahead * window_m
        last = ahead * (goal[0] - far) <= 0.0
        if last:
            far = goal[0] + ahead * PLAN_MARGIN_M
        lo, hi = min(near, far), max(near, far)
        fp = FieldPlanner(method, params, width_m, goal, obstacles, radii, s_range=(lo, hi))
        steps = max_steps if last else min(piece_steps, max_steps)
        ro = fp.rollout(here, steps, heading0_rad=theta)
        pieces.append(ro.path[1:])
        max_steps -= len(ro.path) - 1
        if last or ro.reason != "max_steps" or max_steps <= 0:
            break
        here = ro.path[-1]
        ds, dd = ro.path[-1] - ro.path[-2]
        theta = math.atan2(dd, ds)  # the last step's heading: the turn limit goes on from it
    return evaluate(method, np.vstack(pieces), ro.reason, fp.obstacles)


def evaluate(method: str, path: np.ndarray, reason: str, obstacles: np.ndarray) -> PlanResult:
    success = reason == "success"
    s_total = ev.path_length_m(path)
    omega = ev.omega_max_deg_per_step(path)
    return PlanResult(
        method=method,
        path=path,
        success=success,
        reason=reason,
        s_total_m=s_total,
        omega_max_deg_per_step=omega,
        vf=ev.value_function(success, s_total, omega),
        min_clearance_m=ev.min_clearance_m(path, obstacles),
        steps=len(path) - 1,
    )

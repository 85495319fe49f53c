"""Artificial potential field planners: the paper's improved APF, Khatib's, and improved-plus.

Methods (by these names):

``improved``
    The paper's method, faithful to APF.md: capped attraction with the distance factor
    (eq. 1-2), elliptic repulsion scopes with the goal-distance factor (eq. 3-6), the tree-row
    boundary field (eq. 7), heading atan2 of the total force (eq. 8) and fixed steps
    (eq. 14-15). Every ambiguous choice is a field of :class:`ApfParams`.
``traditional``
    Khatib (1986): quadratic attraction, circular repulsion of radius rho0, no boundary field.
``traditional-m1``
    Khatib's repulsion times the goal-distance factor rho_g^m (Ge and Cui), m = 1.
``improved-plus``
    Our improvement on the paper. Running the paper's field shows three faults (APF.md):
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
       clearance (obstacle radius + 0.2 m, rows 0.2 m) are not free at all.
    3. *The valley follows the goal.* No lateral term pulls toward the lane centre, so a goal
       off the centre line is reached.
    4. *Bounded turning.* The descent direction is the lowest value on a circle of look-ahead
       radius around the robot (robust on the ridges behind obstacles, where a gradient is
       undefined), and the heading may change by at most ``step / plus_min_turn_radius_m``
       per step: the vehicle's smallest comfortable turning radius, a kinematic fact, bounds
       omega_max by construction.

Pure numpy/scipy: no I/O. ``FieldPlanner.heading`` is the single-step heading function the
controller calls every tick; :func:`plan` rolls it out from start to goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_ctl.config.planner import ApfParams
from mower_ctl.messages import PlanResult
from mower_ctl.planning import evaluation as ev
from mower_ctl.planning import fields
from mower_ctl.planning.navgrid import NavigationFunction, NavParams

METHODS = ("improved", "traditional", "traditional-m1", "improved-plus")
REASONS = ("success", "collision", "boundary_collision", "local_minimum", "max_steps")

# Hard clearance of improved-plus beyond an obstacle's radius and inside the rows (m).
PLUS_HARD_CLEARANCE_M = 0.2
PLUS_ROW_HARD_M = 0.2
_LOOKAHEAD_DIRECTIONS = 72


@dataclass(frozen=True, slots=True)
class Rollout:
    path: np.ndarray  # (N, 2)
    reason: str


class FieldPlanner:
    """One method's field for a lane, a goal and a set of obstacles (row frame).

    Build one per obstacle update; call :meth:`heading` per tick or :meth:`rollout`.
    ``s_range`` bounds the navigation grid of improved-plus (defaults around start and goal).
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
        obs = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, float).reshape(-1, 2)
        self.obstacles = obs
        self.radii = (
            np.full(len(obs), 0.1) if radii is None else np.asarray(radii, float).reshape(-1)
        )
        self.edge_v = (
            params.edge_v if params.edge_v is not None else fields.edge_v_continuous(self.width_m)
        )
        self.nav: NavigationFunction | None = None
        if method == "improved-plus":
            lo, hi = s_range if s_range is not None else (self.goal[0] - 25.0, self.goal[0] + 2.0)
            p = params
            self.nav = NavigationFunction(
                self.goal,
                obs,
                self.radii,
                self.width_m,
                (min(lo, self.goal[0] - 1.0), max(hi, self.goal[0] + 1.0)),
                NavParams(
                    hard_clearance_m=PLUS_HARD_CLEARANCE_M,
                    soft_clearance_m=PLUS_HARD_CLEARANCE_M + p.plus_margin_m,
                    row_hard_m=PLUS_ROW_HARD_M,
                    row_soft_m=PLUS_ROW_HARD_M + p.plus_row_margin_m,
                    cell_m=p.plus_grid_m,
                ),
            )
            ang = np.linspace(0.0, 2 * math.pi, _LOOKAHEAD_DIRECTIONS, endpoint=False)
            self._ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            self._ring_angles = ang

    # ------------------------------------------------------------ fields

    def terms(self, X: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each force term and its potential at points X (P, 2): name -> (F, U)."""
        p, X = self.p, np.atleast_2d(np.asarray(X, float))
        if self.method == "improved":
            F1, F2, U = fields.repulsion_elliptic(
                X, self.obstacles, self.goal, p.eta_rep, p.rho0_m, p.rho1, p.robot_radius_m
            )
            return {
                "attraction": fields.attraction_capped(X, self.goal, p.k_att, p.d_star_m),
                "repulsion": (F1 + F2, U),
                "boundary": fields.boundary_field(X, p.eta_edge, self.width_m, self.edge_v),
            }
        if self.method == "traditional":
            return {
                "attraction": fields.attraction_quadratic(X, self.goal, p.k_att),
                "repulsion": fields.repulsion_khatib(X, self.obstacles, p.eta_rep, p.rho0_m),
            }
        if self.method == "traditional-m1":
            return {
                "attraction": fields.attraction_quadratic(X, self.goal, p.k_att),
                "repulsion": fields.repulsion_goal_factor(
                    X, self.obstacles, self.goal, p.eta_rep, p.rho0_m, p.traditional_m
                ),
            }
        assert self.nav is not None
        return {"navigation": (np.full_like(X, np.nan), p.k_att * self.nav.value(X))}

    def force(self, X: np.ndarray) -> np.ndarray:
        """Total force, eq. (8), at points X (P, 2) (not defined for improved-plus)."""
        F = np.zeros_like(np.atleast_2d(X), dtype=float)
        for f, _ in self.terms(X).values():
            F = F + f
        return F

    def heading(self, X: np.ndarray, prev_heading_rad: float | None = None) -> float:
        """The planner's heading at X (row frame, radians from +s), eq. (8)/(14)-(15)."""
        X = np.asarray(X, float).reshape(1, 2)
        if self.nav is None:
            F = self.force(X)[0]
            return math.atan2(F[1], F[0])
        # improved-plus: lowest navigation value on the look-ahead circle, rate-limited.
        p = self.p
        la = max(p.step_m, 0.4)
        rho_g = float(np.hypot(*(self.goal - X[0])))
        if rho_g <= la:
            want = math.atan2(self.goal[1] - X[0, 1], self.goal[0] - X[0, 0])
        else:
            vals = self.nav.value(X + la * self._ring)
            want = float(self._ring_angles[int(np.argmin(vals))])
        if prev_heading_rad is None:
            return want
        limit = p.step_m / p.plus_min_turn_radius_m
        delta = float(ev.wrap_rad(want - prev_heading_rad))
        return prev_heading_rad + max(-limit, min(limit, delta))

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
        X = np.asarray(start, float).reshape(2).copy()
        path = np.empty((max_steps + 1, 2))
        path[0] = X
        rho_g = np.empty(max_steps + 1)
        rho_g[0] = math.hypot(*(X - self.goal))
        best = np.empty(max_steps + 1)
        best[0] = rho_g[0]
        W = p.stall_window_steps
        need = p.stall_min_progress * W * l
        theta = heading0_rad
        obs, rad = self.obstacles, self.radii
        reason = "max_steps"
        n = 0
        for i in range(1, max_steps + 1):
            theta = self.heading(X, theta)
            Xn = X + l * np.array([math.cos(theta), math.sin(theta)])
            path[i] = Xn
            n = i
            if len(obs):
                dseg = ev.segment_point_distances(X[None], Xn[None], obs)[0]
                if np.any(dseg < rad):
                    reason = "collision"
                    break
            if abs(Xn[1]) >= half:
                reason = "boundary_collision"
                break
            X = Xn
            rho_g[i] = math.hypot(X[0] - self.goal[0], X[1] - self.goal[1])
            best[i] = min(best[i - 1], rho_g[i])
            if stop_at_goal and rho_g[i] <= p.goal_tolerance_m:
                reason = "success"
                break
            if check_stall and i >= W and best[i - W] - best[i] < need:
                reason = "local_minimum"
                break
        return Rollout(path[: n + 1].copy(), reason)


def max_steps_for(params: ApfParams, start: np.ndarray, goal: np.ndarray) -> int:
    return int(math.ceil(params.max_length_factor * math.dist(start, goal) / params.step_m)) + 50


def plan(
    method: str,
    params: ApfParams,
    width_m: float,
    start: tuple[float, float] | np.ndarray,
    goal: tuple[float, float] | np.ndarray,
    obstacles: np.ndarray | None = None,
    radii: np.ndarray | None = None,
) -> PlanResult:
    """Plan from start to goal with one method and evaluate it with the paper's model."""
    start = np.asarray(start, float).reshape(2)
    goal = np.asarray(goal, float).reshape(2)
    lo, hi = min(start[0], goal[0]) - 2.0, max(start[0], goal[0]) + 2.0
    fp = FieldPlanner(method, params, width_m, goal, obstacles, radii, s_range=(lo, hi))
    ro = fp.rollout(start, max_steps_for(params, start, goal))
    return evaluate(method, ro.path, ro.reason, fp.obstacles)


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

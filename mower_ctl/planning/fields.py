"""Potential-field terms of the paper (docs/planner.md), at one robot position.

Every function takes the robot position (s, d) in the row frame (metres) and returns the
force components and the potential, ``(F_s, F_d, U)``; each force is the negative gradient
of its potential where both are smooth (tests check this numerically at such points; across
an ellipse's edge the repulsion potential itself jumps, as the paper's does). Obstacles are
sequences of (s0, d0) centres, usually the few within reach (see :class:`ObstacleWindow`).
Plain floats: the controller evaluates this every planning step of every tick, where numpy's
per-call cost would dominate.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Iterable, Sequence

_EPS = 1e-12
Centre = tuple[float, float]


def attraction_capped(
    s: float, d: float, gs: float, gd: float, k: float, d_star_m: float
) -> tuple[float, float, float]:
    """Attraction with the distance factor, eq. (1)-(2).

    U = 1/2 k rho_g^2 inside d*, 1/2 k d* rho_g beyond (continuous at d*).
    F = -k (X - X_g) inside, -1/2 k d* (X - X_g)/rho_g beyond: the magnitude halves at d*.
    """
    es, ed = s - gs, d - gd
    rho_g = math.hypot(es, ed)
    if rho_g <= d_star_m:
        return -k * es, -k * ed, 0.5 * k * rho_g * rho_g  # eq. (1), (2) first case
    c = 0.5 * k * d_star_m / rho_g
    return -c * es, -c * ed, 0.5 * k * d_star_m * rho_g  # eq. (1), (2) second case


def attraction_quadratic(
    s: float, d: float, gs: float, gd: float, k: float
) -> tuple[float, float, float]:
    """Khatib's attraction: U = 1/2 k rho_g^2, F = -k (X - X_g)."""
    es, ed = s - gs, d - gd
    return -k * es, -k * ed, 0.5 * k * (es * es + ed * ed)


def in_ellipse(s: float, d: float, s0: float, d0: float, rho0_m: float, rho1_m: float) -> bool:
    """The elliptic scope ((s-s0)/rho0)^2 + ((d-d0)/rho1)^2 <= 1 of eq. (3) ("= 1" read "<= 1")."""
    a, b = (s - s0) / rho0_m, (d - d0) / rho1_m
    return a * a + b * b <= 1.0


def repulsion_elliptic(
    s: float,
    d: float,
    obstacles: Iterable[Centre],
    gs: float,
    gd: float,
    eta: float,
    rho0_m: float,
    rho1_m: float,
    robot_radius_m: float,
) -> tuple[float, float, float, float, float]:
    """Elliptic repulsion with the goal-distance factor, eq. (3)-(6), summed over obstacles.

    U = 1/2 eta (1/rho - 1/rho0) g(rho_g) inside each ellipse, g = 1 - exp(-rho_g^2/R^2): the
    goal-distance factor of eq. (3), (5) and (6) (eq. (4) sums the two forces).
    Returns (F1_s, F1_d, F2_s, F2_d, U): F_rep1 away from the obstacles (eq. 5), F_rep2 toward
    the goal (eq. 6).
    """
    es, ed = s - gs, d - gd
    rho_g = math.hypot(es, ed)
    R2 = robot_radius_m * robot_radius_m
    e = math.exp(-rho_g * rho_g / R2)
    g = 1.0 - e
    f1s = f1d = bracket = 0.0
    for s0, d0 in obstacles:
        if not in_ellipse(s, d, s0, d0, rho0_m, rho1_m):
            continue
        os_, od = s - s0, d - d0
        rho = max(math.hypot(os_, od), _EPS)
        bracket += 1.0 / rho - 1.0 / rho0_m
        c = 0.5 * eta * g / (rho * rho * rho)  # eq. (5): 1/2 eta g / rho^2 * unit(X - X0)
        f1s += c * os_
        f1d += c * od
    # eq. (6): 1/2 eta (1/rho - 1/rho0) exp(-rho_g^2/R^2) 2 rho_g/R^2 * unit(X_g - X)
    c2 = 0.5 * eta * bracket * e * 2.0 / R2  # (2 rho_g / R^2) / rho_g
    return f1s, f1d, -c2 * es, -c2 * ed, 0.5 * eta * bracket * g


def repulsion_khatib(
    s: float, d: float, obstacles: Iterable[Centre], eta: float, rho0_m: float
) -> tuple[float, float, float]:
    """Khatib (1986): U = 1/2 eta (1/rho - 1/rho0)^2 inside a circle of radius rho0."""
    fs = fd = U = 0.0
    for s0, d0 in obstacles:
        os_, od = s - s0, d - d0
        rho = max(math.hypot(os_, od), _EPS)
        if rho > rho0_m:
            continue
        b = 1.0 / rho - 1.0 / rho0_m
        U += 0.5 * eta * b * b
        c = eta * b / (rho * rho * rho)
        fs += c * os_
        fd += c * od
    return fs, fd, U


def repulsion_goal_factor(
    s: float,
    d: float,
    obstacles: Iterable[Centre],
    gs: float,
    gd: float,
    eta: float,
    rho0_m: float,
    m: float,
) -> tuple[float, float, float]:
    """Khatib's repulsion times rho_g^m (Ge and Cui): U = U_khatib rho_g^m, so
    F = F_khatib rho_g^m - m U_khatib rho_g^(m-1) unit(X - X_g)."""
    es, ed = s - gs, d - gd
    rho_g = max(math.hypot(es, ed), _EPS)
    fs, fd, u = repulsion_khatib(s, d, obstacles, eta, rho0_m)
    rg_m = rho_g**m
    c_goal = m * u * rg_m / (rho_g * rho_g)
    return fs * rg_m - c_goal * es, fd * rg_m - c_goal * ed, u * rg_m


def edge_v_continuous(width_m: float) -> float:
    """The choice v = d_r^2 / 3 = L^2 / 48 that makes eq. (7) continuous at d = +-L/4."""
    return (width_m / 4.0) ** 2 / 3.0


def boundary_field(
    d: float, eta_edge: float, width_m: float, v: float | None = None
) -> tuple[float, float]:
    """Tree-row boundary field, eq. (7), across the row only: returns (F_d, U).

    Section lines d_l = -L/4, d_r = +L/4; U = eta_edge v exp(d_l - d) left of d_l,
    eta_edge d^2/3 between (both middle pieces positive), eta_edge v exp(d - d_r) right of d_r.
    """
    v = edge_v_continuous(width_m) if v is None else v
    d_l, d_r = -width_m / 4.0, width_m / 4.0
    if d <= d_l:
        u = eta_edge * v * math.exp(min(d_l - d, 50.0))
        return u, u
    if d >= d_r:
        u = eta_edge * v * math.exp(min(d - d_r, 50.0))
        return -u, u
    return -2.0 * eta_edge * d / 3.0, eta_edge * d * d / 3.0


class ObstacleWindow:
    """Obstacle centres sorted along the row, to fetch those within a reach of s quickly."""

    def __init__(self, centres: Sequence[Centre]):
        pts = sorted((float(a), float(b)) for a, b in centres)
        self.centres = pts
        self._s = [p[0] for p in pts]

    def near(self, s: float, reach_m: float) -> list[Centre]:
        lo = bisect_left(self._s, s - reach_m)
        hi = bisect_right(self._s, s + reach_m)
        return self.centres[lo:hi]

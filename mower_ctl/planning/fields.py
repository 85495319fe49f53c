"""Potential-field terms of the paper (APF.md), vectorized over points and obstacles.

Every function takes robot positions ``X`` of shape (P, 2) in the row frame [s, d] (metres)
and returns ``(force, potential)`` with shapes (P, 2) and (P,). Each force is the negative
gradient of its potential (tests check this numerically). Obstacles are (M, 2) centres.
Pure numpy: no I/O, no state.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def attraction_capped(
    X: np.ndarray, goal: np.ndarray, k: float, d_star_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Attraction with the distance factor, eq. (1)-(2).

    U = 1/2 k rho_g^2 inside d*, 1/2 k d* rho_g beyond (continuous at d*).
    F = -k (X - X_g) inside, -1/2 k d* (X - X_g)/rho_g beyond: the magnitude halves at d*.
    """
    diff = X - goal
    rho_g = np.hypot(diff[:, 0], diff[:, 1])
    inside = rho_g <= d_star_m
    U = np.where(inside, 0.5 * k * rho_g**2, 0.5 * k * d_star_m * rho_g)  # eq. (1)
    scale = np.where(inside, k, 0.5 * k * d_star_m / np.maximum(rho_g, _EPS))  # eq. (2)
    return -scale[:, None] * diff, U


def attraction_quadratic(
    X: np.ndarray, goal: np.ndarray, k: float
) -> tuple[np.ndarray, np.ndarray]:
    """Khatib's attraction: U = 1/2 k rho_g^2, F = -k (X - X_g)."""
    diff = X - goal
    return -k * diff, 0.5 * k * np.einsum("ij,ij->i", diff, diff)


def _pairs(X: np.ndarray, obstacles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offsets X - X_0 (P, M, 2) and distances rho (P, M)."""
    off = X[:, None, :] - obstacles[None, :, :]
    return off, np.maximum(np.hypot(off[..., 0], off[..., 1]), _EPS)


def ellipse_inside(
    X: np.ndarray, obstacles: np.ndarray, rho0_m: float, rho1_m: float
) -> np.ndarray:
    """(P, M) mask of the elliptic scope ((s-s0)/rho0)^2 + ((d-d0)/rho1)^2 <= 1, eq. (3)."""
    off = X[:, None, :] - obstacles[None, :, :]
    return (off[..., 0] / rho0_m) ** 2 + (off[..., 1] / rho1_m) ** 2 <= 1.0


def repulsion_elliptic(
    X: np.ndarray,
    obstacles: np.ndarray,
    goal: np.ndarray,
    eta: float,
    rho0_m: float,
    rho1_m: float,
    robot_radius_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Elliptic repulsion with the goal-distance factor, eq. (3)-(6).

    U = 1/2 eta (1/rho - 1/rho0) g(rho_g), g = 1 - exp(-rho_g^2/R^2), inside the ellipse.
    Returns (F_rep1, F_rep2, U): F_rep1 pushes away from the obstacle (eq. 5), F_rep2 pulls
    toward the goal (eq. 6); both summed over obstacles.
    """
    P = X.shape[0]
    if obstacles.shape[0] == 0:
        z = np.zeros((P, 2))
        return z, z.copy(), np.zeros(P)
    off, rho = _pairs(X, obstacles)
    inside = ellipse_inside(X, obstacles, rho0_m, rho1_m)
    gdiff = X - goal
    rho_g = np.hypot(gdiff[:, 0], gdiff[:, 1])
    e = np.exp(-(rho_g**2) / robot_radius_m**2)
    g = 1.0 - e  # eq. (4)
    bracket = np.where(inside, 1.0 / rho - 1.0 / rho0_m, 0.0)
    U = 0.5 * eta * bracket.sum(axis=1) * g  # eq. (3)
    # eq. (5): 1/2 eta g / rho^2 * unit(X - X0)
    mag1 = np.where(inside, 0.5 * eta / rho**2, 0.0) * g[:, None]
    F1 = np.einsum("pm,pmk->pk", mag1 / rho, off)
    # eq. (6): 1/2 eta (1/rho - 1/rho0) exp(-rho_g^2/R^2) 2 rho_g / R^2 * unit(X_g - X)
    mag2 = 0.5 * eta * bracket.sum(axis=1) * e * 2.0 * rho_g / robot_radius_m**2
    F2 = (mag2 / np.maximum(rho_g, _EPS))[:, None] * -gdiff
    return F1, F2, U


def repulsion_khatib(
    X: np.ndarray, obstacles: np.ndarray, eta: float, rho0_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Khatib (1986): U = 1/2 eta (1/rho - 1/rho0)^2 inside a circle of radius rho0."""
    P = X.shape[0]
    if obstacles.shape[0] == 0:
        return np.zeros((P, 2)), np.zeros(P)
    off, rho = _pairs(X, obstacles)
    b = np.where(rho <= rho0_m, 1.0 / rho - 1.0 / rho0_m, 0.0)
    U = 0.5 * eta * (b**2).sum(axis=1)
    mag = eta * b / rho**2
    return np.einsum("pm,pmk->pk", mag / rho, off), U


def repulsion_goal_factor(
    X: np.ndarray, obstacles: np.ndarray, goal: np.ndarray, eta: float, rho0_m: float, m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Khatib's repulsion times rho_g^m (Ge and Cui): U = 1/2 eta (1/rho - 1/rho0)^2 rho_g^m."""
    P = X.shape[0]
    if obstacles.shape[0] == 0:
        return np.zeros((P, 2)), np.zeros(P)
    off, rho = _pairs(X, obstacles)
    b = np.where(rho <= rho0_m, 1.0 / rho - 1.0 / rho0_m, 0.0)
    gdiff = X - goal
    rho_g = np.maximum(np.hypot(gdiff[:, 0], gdiff[:, 1]), _EPS)
    b2 = (b**2).sum(axis=1)
    U = 0.5 * eta * b2 * rho_g**m
    F_away = np.einsum("pm,pmk->pk", eta * b / rho**3, off) * (rho_g**m)[:, None]
    F_goal = (-0.5 * m * eta * b2 * rho_g ** (m - 1.0) / rho_g)[:, None] * gdiff
    return F_away + F_goal, U


def edge_v_continuous(width_m: float) -> float:
    """The choice v = d_r^2 / 3 = L^2 / 48 that makes eq. (7) continuous at d = +-L/4."""
    return (width_m / 4.0) ** 2 / 3.0


def boundary_field(
    X: np.ndarray, eta_edge: float, width_m: float, v: float | None = None, centre_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Tree-row boundary field, eq. (7), a function of the lateral offset d only.

    Section lines at d_l = -L/4, d_r = +L/4 around ``centre_m`` (the lane centre in the paper).
    U = eta_edge v exp(d_l - d) left of d_l, eta_edge d^2/3 between, eta_edge v exp(d - d_r)
    right of d_r.
    """
    v = edge_v_continuous(width_m) if v is None else v
    d = X[:, 1] - centre_m
    d_l, d_r = -width_m / 4.0, width_m / 4.0
    left, right = d <= d_l, d >= d_r
    U = np.where(
        left,
        eta_edge * v * np.exp(np.minimum(d_l - d, 50.0)),
        np.where(right, eta_edge * v * np.exp(np.minimum(d - d_r, 50.0)), eta_edge * d**2 / 3.0),
    )
    dU = np.where(
        left,
        -eta_edge * v * np.exp(np.minimum(d_l - d, 50.0)),
        np.where(right, eta_edge * v * np.exp(np.minimum(d - d_r, 50.0)), 2.0 * eta_edge * d / 3.0),
    )
    F = np.zeros_like(X, dtype=float)
    F[:, 1] = -dU
    return F, U

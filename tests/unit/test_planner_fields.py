"""Each force term is the negative gradient of its potential; scopes, caps and jumps."""

import math

import numpy as np
import pytest

from mower_ctl.config.planner import PAPER_FIELD, PAPER_SIM
from mower_ctl.planning import fields
from mower_ctl.planning.apf import FieldPlanner

GOAL = (20.0, 0.1)
OBS = [(3.0, 0.2), (7.0, -0.4), (10.0, 0.3), (13.0, -0.2), (15.0, 0.5), (17.0, -0.4)]
H = 1e-6


def numerical_grad(U, s, d):
    return (
        (U(s + H, d) - U(s - H, d)) / (2 * H),
        (U(s, d + H) - U(s, d - H)) / (2 * H),
    )


def smooth_here(fp, s, d, tol=1e-3):
    """Off the ellipse/circle edges, the d* circle, the section lines and the centres:
    the potentials have kinks exactly there (by the paper's design)."""
    p = fp.p
    for s0, d0 in OBS:
        q = math.sqrt(((s - s0) / p.rho0_m) ** 2 + ((d - d0) / p.rho1) ** 2)
        rho = math.hypot(s - s0, d - d0)
        if abs(q - 1) < tol or abs(rho - p.rho0_m) < tol or rho < 0.05:
            return False
    rho_g = math.hypot(s - GOAL[0], d - GOAL[1])
    return abs(rho_g - p.d_star_m) > tol and abs(abs(d) - fp.width_m / 4) > tol


@pytest.mark.parametrize("method", ["improved", "traditional", "traditional-m1"])
@pytest.mark.parametrize("params", [PAPER_SIM, PAPER_FIELD], ids=["sim", "field"])
def test_every_force_term_is_minus_gradient_of_its_potential(method, params):
    rng = np.random.default_rng(7)
    fp = FieldPlanner(method, params, 4.0, GOAL, np.array(OBS))
    checked = {}
    for s, d in rng.uniform((0.0, -1.9), (20.0, 1.9), size=(400, 2)):
        if not smooth_here(fp, s, d):
            continue
        for name, (fs, fd, _) in fp.terms(s, d).items():
            gs, gd = numerical_grad(lambda a, b, name=name: fp.terms(a, b)[name][2], s, d)
            tol = 1e-5 * max(1.0, abs(fs), abs(fd))
            assert fs == pytest.approx(-gs, abs=tol) and fd == pytest.approx(-gd, abs=tol), name
            checked[name] = max(checked.get(name, 0.0), math.hypot(fs, fd))
    # every term was exercised where it is not zero
    assert all(v > 0.1 for v in checked.values()) and len(checked) >= 2, checked


def _inside_points(rng, p, n=50):
    for s0, d0 in OBS:
        a = rng.uniform(0, 2 * np.pi, n)
        r = np.sqrt(rng.uniform(0.02, 0.98, n))
        yield from zip(s0 + r * p.rho0_m * np.cos(a), d0 + r * p.rho1 * np.sin(a), strict=True)


def test_repulsion_terms_inside_scopes():
    """Inside the ellipses, where eq. (5) and (6) both act."""
    rng = np.random.default_rng(3)
    p = PAPER_SIM
    fp = FieldPlanner("improved", p, 4.0, GOAL, np.array(OBS))
    args = (GOAL[0], GOAL[1], p.eta_rep, p.rho0_m, p.rho1, p.robot_radius_m)
    single = 0
    for s, d in _inside_points(rng, p):
        if not smooth_here(fp, s, d):
            continue
        f1s, f1d, f2s, f2d, _ = fields.repulsion_elliptic(s, d, OBS, *args)
        gs, gd = numerical_grad(lambda a, b: fields.repulsion_elliptic(a, b, OBS, *args)[4], s, d)
        assert f1s + f2s == pytest.approx(-gs, rel=1e-4, abs=1e-4)
        assert f1d + f2d == pytest.approx(-gd, rel=1e-4, abs=1e-4)
        # F_rep2 pulls toward the goal
        assert f2s * (GOAL[0] - s) + f2d * (GOAL[1] - d) >= 0
        inside = [o for o in OBS if fields.in_ellipse(s, d, *o, p.rho0_m, p.rho1)]
        if len(inside) == 1:  # F_rep1 pushes away from the one obstacle in scope
            single += 1
            assert f1s * (s - inside[0][0]) + f1d * (d - inside[0][1]) > 0
    assert single > 100


def test_ellipse_scope():
    o = [(5.0, 0.0)]
    for s, d in [(6.99, 0.0), (5.0, 0.99), (3.01, 0.0), (6.0, 0.8)]:
        assert fields.in_ellipse(s, d, 5.0, 0.0, 2.0, 1.0)
    for s, d in [(7.01, 0.0), (5.0, 1.01), (6.5, 0.8)]:
        assert not fields.in_ellipse(s, d, 5.0, 0.0, 2.0, 1.0)
        assert fields.repulsion_elliptic(s, d, o, *GOAL, 20, 2, 1, 0.5) == (0, 0, 0, 0, 0)
    # the paper's field jumps on entry (F_rep1 is not zero on the edge): docs/planner.md
    f1s, f1d, *_ = fields.repulsion_elliptic(6.999, 0.0, o, *GOAL, 20, 2, 1, 0.5)
    assert math.hypot(f1s, f1d) == pytest.approx(0.5 * 20 / 2.0**2, rel=1e-2)


def test_attraction_cap_and_jump_at_d_star():
    k, d_star = 15.0, 4.0  # rho0 = 2
    fi = fields.attraction_capped(d_star - 1e-9, 0.0, 0.0, 0.0, k, d_star)
    fo = fields.attraction_capped(d_star + 1e-9, 0.0, 0.0, 0.0, k, d_star)
    ff = fields.attraction_capped(50.0, 30.0, 0.0, 0.0, k, d_star)
    assert math.hypot(fi[0], fi[1]) == pytest.approx(60.0)
    assert math.hypot(fo[0], fo[1]) == pytest.approx(30.0)  # halves as it crosses d*
    assert math.hypot(ff[0], ff[1]) == pytest.approx(30.0)  # capped far away
    assert fi[2] == pytest.approx(fo[2], rel=1e-8)  # the potential is continuous
    assert ff[0] * 50 + ff[1] * 30 < 0  # toward the goal


def test_boundary_field_continuous_and_confining():
    L, eta = 4.0, 35.0
    assert fields.edge_v_continuous(L) == pytest.approx(1.0 / 3.0)
    for d_edge in (-L / 4, L / 4):
        ua = fields.boundary_field(d_edge - 1e-9, eta, L)[1]
        ub = fields.boundary_field(d_edge + 1e-9, eta, L)[1]
        assert ua == pytest.approx(ub, rel=1e-7)
    d = np.linspace(-1.99, 1.99, 801)
    F = np.array([fields.boundary_field(x, eta, L)[0] for x in d])
    U = np.array([fields.boundary_field(x, eta, L)[1] for x in d])
    # it pushes toward the lane centre everywhere, harder near the rows
    assert np.all(F[d > 0.01] < 0) and np.all(F[d < -0.01] > 0)
    assert U.argmin() == np.abs(d).argmin()
    assert abs(F[-1]) > abs(F[d.size // 2 + 100])
    # a v other than L^2/48 breaks continuity: it really is a parameter
    ua = fields.boundary_field(1.0 - 1e-9, eta, L, v=1.0)[1]
    ub = fields.boundary_field(1.0 + 1e-9, eta, L, v=1.0)[1]
    assert ub - ua == pytest.approx(eta * (1.0 - 1.0 / 3.0), rel=1e-6)


def test_obstacle_window_returns_exactly_those_in_reach():
    rng = np.random.default_rng(5)
    pts = rng.uniform((0, -2), (50, 2), size=(300, 2))
    w = fields.ObstacleWindow(pts.tolist())
    for s in rng.uniform(-5, 55, 50):
        got = sorted(w.near(s, 3.0))
        want = sorted(map(tuple, pts[np.abs(pts[:, 0] - s) <= 3.0].tolist()))
        assert got == want


def test_improved_plus_heading_rate_is_bounded():
    fp = FieldPlanner("improved-plus", PAPER_SIM, 4.0, GOAL, np.array(OBS), s_range=(-2, 22))
    limit = PAPER_SIM.step_m / PAPER_SIM.plus_min_turn_radius_m
    prev = math.pi / 2  # pointing across the row: the goal wants a big turn
    assert abs(fp.heading(0.0, 0.1, prev) - prev) == pytest.approx(limit)
    assert abs(fp.heading(0.0, 0.1)) < 0.6  # unconstrained: down the row toward the goal
    # its potential has its minimum at the goal and rises away from it
    vals = [fp.terms(s, 0.1)["navigation"][2] for s in (19.9, 18.0, 12.0, 1.0)]
    assert vals == sorted(vals) and vals[0] < 0.2 * PAPER_SIM.k_att


def test_obstacles_at_the_same_s_keep_their_own_radii():
    # two obstacles level with each other, listed with the larger d first: the collision
    # test must pair each centre with its own radius (the window sorts by s, then d)
    p = FieldPlanner(
        "improved", PAPER_FIELD, 4.0, (20.0, 0.0), [(5.0, 1.0), (5.0, -1.0)], [0.6, 0.1]
    )
    assert p._hits(4.0, 0.5, 6.0, 0.5)  # passes 0.5 m from the big one (radius 0.6)
    assert not p._hits(4.0, -0.5, 6.0, -0.5)  # 0.5 m from the small one (radius 0.1)
    assert p.obstacles.tolist() == [[5.0, -1.0], [5.0, 1.0]] and p.radii.tolist() == [0.1, 0.6]

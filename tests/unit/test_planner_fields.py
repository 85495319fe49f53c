"""Each force term is the negative gradient of its potential; scopes, caps and jumps."""

import numpy as np
import pytest

from mower_ctl.config.planner import PAPER_FIELD, PAPER_SIM
from mower_ctl.planning import fields
from mower_ctl.planning.apf import FieldPlanner

GOAL = np.array([20.0, 0.1])
OBS = np.array([[3.0, 0.2], [7.0, -0.4], [10.0, 0.3], [13.0, -0.2], [15.0, 0.5], [17.0, -0.4]])


def numerical_grad(fn, X, h=1e-6):
    g = np.zeros_like(X)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        g[:, k] = (fn(X + e) - fn(X - e)) / (2 * h)
    return g


def _points(rng, n, lo=(0.0, -1.9), hi=(20.0, 1.9)):
    return rng.uniform(lo, hi, size=(n, 2))


def _away_from_edges(planner, X):
    """Points where every term is smooth: off the ellipse/circle edges, the d* sphere,
    the section lines and obstacle centres (the potentials have kinks exactly there)."""
    p = planner.p
    off = X[:, None, :] - planner.obstacles[None]
    q = np.sqrt((off[..., 0] / p.rho0_m) ** 2 + (off[..., 1] / p.rho1) ** 2)
    rho = np.hypot(off[..., 0], off[..., 1])
    rho_g = np.hypot(*(X - planner.goal).T)
    d = X[:, 1]
    ok = (
        (np.abs(q - 1).min(axis=1) > 1e-3)
        & (np.abs(rho - p.rho0_m).min(axis=1) > 1e-3)
        & (rho.min(axis=1) > 0.05)
        & (np.abs(rho_g - p.d_star_m) > 1e-3)
        & (np.abs(np.abs(d) - planner.width_m / 4) > 1e-3)
    )
    return X[ok]


@pytest.mark.parametrize("method", ["improved", "traditional", "traditional-m1"])
@pytest.mark.parametrize("params", [PAPER_SIM, PAPER_FIELD], ids=["sim", "field"])
def test_every_force_term_is_minus_gradient_of_its_potential(method, params):
    rng = np.random.default_rng(7)
    fp = FieldPlanner(method, params, 4.0, GOAL, OBS)
    X = _away_from_edges(fp, _points(rng, 400))
    assert len(X) > 300
    for name, (F, _) in fp.terms(X).items():
        grad = numerical_grad(lambda P, name=name: fp.terms(P)[name][1], X)
        scale = np.maximum(1.0, np.abs(F))
        np.testing.assert_allclose(F, -grad, atol=2e-4 * scale.max(), rtol=2e-5, err_msg=name)
        # and inside a scope the term is not trivially zero
        assert np.abs(F).max() > 0.1, name


def test_repulsion_terms_inside_scopes_are_minus_gradient():
    """Points drawn *inside* the ellipses, where eq. (5) and (6) both act."""
    rng = np.random.default_rng(3)
    p = PAPER_SIM
    X = []
    for s0, d0 in OBS:
        a = rng.uniform(0, 2 * np.pi, 50)
        r = np.sqrt(rng.uniform(0.02, 0.98, 50))
        X.append(np.stack([s0 + r * p.rho0_m * np.cos(a), d0 + r * p.rho1 * np.sin(a)], 1))
    X = np.concatenate(X)
    fp = FieldPlanner("improved", p, 4.0, GOAL, OBS)
    X2 = _away_from_edges(fp, X)
    F1, F2, U = fields.repulsion_elliptic(X2, OBS, GOAL, p.eta_rep, p.rho0_m, p.rho1, 0.5)
    grad = numerical_grad(
        lambda P: fields.repulsion_elliptic(P, OBS, GOAL, p.eta_rep, p.rho0_m, p.rho1, 0.5)[2], X2
    )
    np.testing.assert_allclose(F1 + F2, -grad, rtol=1e-4, atol=1e-4)
    # F_rep1 points away from the nearest obstacle; F_rep2 toward the goal
    inside = fields.ellipse_inside(X2, OBS, p.rho0_m, p.rho1)
    near = OBS[np.argmax(inside, axis=1)]  # the obstacle whose scope holds the point
    single = inside.sum(axis=1) == 1
    assert single.sum() > 100
    assert np.all(np.einsum("ij,ij->i", F1[single], (X2 - near)[single]) > 0)
    assert np.all(np.einsum("ij,ij->i", F2, GOAL - X2) >= 0)


def test_ellipse_scope():
    p = PAPER_SIM  # rho0 2, rho1 1
    o = np.array([[5.0, 0.0]])
    inside = np.array([[6.99, 0.0], [5.0, 0.99], [3.01, 0.0], [6.0, 0.8]])
    outside = np.array([[7.01, 0.0], [5.0, 1.01], [6.5, 0.8]])
    assert fields.ellipse_inside(inside, o, p.rho0_m, p.rho1).all()
    assert not fields.ellipse_inside(outside, o, p.rho0_m, p.rho1).any()
    F1, F2, U = fields.repulsion_elliptic(outside, o, GOAL, 20, 2, 1, 0.5)
    assert np.all(F1 == 0) and np.all(F2 == 0) and np.all(U == 0)
    # the paper's field jumps on entry (F_rep1 is not zero on the edge): APF.md
    F1_in, _, _ = fields.repulsion_elliptic(np.array([[6.999, 0.0]]), o, GOAL, 20, 2, 1, 0.5)
    assert np.hypot(*F1_in[0]) == pytest.approx(0.5 * 20 / 2.0**2, rel=1e-2)


def test_attraction_cap_and_jump_at_d_star():
    k, d_star = 15.0, 4.0  # rho0 = 2
    g = np.array([0.0, 0.0])
    just_in = np.array([[d_star - 1e-9, 0.0]])
    just_out = np.array([[d_star + 1e-9, 0.0]])
    far = np.array([[50.0, 30.0]])
    Fi, Ui = fields.attraction_capped(just_in, g, k, d_star)
    Fo, Uo = fields.attraction_capped(just_out, g, k, d_star)
    Ff, _ = fields.attraction_capped(far, g, k, d_star)
    assert np.hypot(*Fi[0]) == pytest.approx(60.0)
    assert np.hypot(*Fo[0]) == pytest.approx(30.0)  # halves as it crosses d*
    assert np.hypot(*Ff[0]) == pytest.approx(30.0)  # capped far away
    assert Ui[0] == pytest.approx(Uo[0], rel=1e-8)  # the potential is continuous
    assert np.dot(Ff[0], far[0]) < 0  # toward the goal


def test_boundary_field_continuous_and_confining():
    L, eta = 4.0, 35.0
    v = fields.edge_v_continuous(L)
    assert v == pytest.approx(1.0 / 3.0)
    for d_edge in (-L / 4, L / 4):
        Ua = fields.boundary_field(np.array([[0.0, d_edge - 1e-9]]), eta, L)[1]
        Ub = fields.boundary_field(np.array([[0.0, d_edge + 1e-9]]), eta, L)[1]
        assert Ua[0] == pytest.approx(Ub[0], rel=1e-7)
    d = np.linspace(-1.99, 1.99, 801)
    X = np.stack([np.zeros_like(d), d], 1)
    F, U = fields.boundary_field(X, eta, L)
    assert np.all(F[:, 0] == 0)
    # it pushes toward the lane centre everywhere, harder near the rows
    assert np.all(F[d > 0.01, 1] < 0) and np.all(F[d < -0.01, 1] > 0)
    assert U.argmin() == np.abs(d).argmin()
    assert abs(F[-1, 1]) > abs(F[d.size // 2 + 100, 1])
    # a v that is not L^2/48 breaks continuity: it really is a parameter
    Ua = fields.boundary_field(np.array([[0.0, 1.0 - 1e-9]]), eta, L, v=1.0)[1]
    Ub = fields.boundary_field(np.array([[0.0, 1.0 + 1e-9]]), eta, L, v=1.0)[1]
    assert Ub[0] - Ua[0] == pytest.approx(eta * (1.0 - 1.0 / 3.0), rel=1e-6)


def test_improved_plus_heading_rate_is_bounded():
    fp = FieldPlanner("improved-plus", PAPER_SIM, 4.0, GOAL, OBS, s_range=(-2, 22))
    limit = PAPER_SIM.step_m / PAPER_SIM.plus_min_turn_radius_m
    prev = np.pi / 2  # pointing across the row: the goal wants a big turn
    th = fp.heading(np.array([0.0, 0.1]), prev)
    assert abs(th - prev) == pytest.approx(limit)
    free = fp.heading(np.array([0.0, 0.1]))
    assert abs(free) < 0.6  # unconstrained: roughly down the row toward the goal

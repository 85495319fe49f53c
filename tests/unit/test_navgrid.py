"""The navigation function of improved-plus: geodesic values, windows, descent."""

import dataclasses
import math

import numpy as np
import pytest

from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.planning.apf import FieldPlanner, plan
from mower_ctl.planning.navgrid import NavigationFunction, NavParams, grid_distance_m

NAV = NavParams(
    hard_clearance_m=0.2, soft_clearance_m=0.4, row_hard_m=0.2, row_soft_m=0.5, cell_m=0.05
)


def test_empty_lane_values_are_straight_distances():
    nav = NavigationFunction(
        np.array([10.0, 0.0]), np.zeros((0, 2)), np.zeros(0), 4.0, (0.0, 11.0), NAV
    )
    pts = np.array([[0.0, 0.0], [5.0, 0.0], [9.0, 0.5], [2.0, -1.0]])
    want = np.hypot(*(pts - [10.0, 0.0]).T)
    # 8-connected grid distances overestimate by at most 1 - cos(22.5 deg) (8 %)
    got = nav.value(pts)
    assert np.all(got >= want - 0.06) and np.all(got <= want * 1.09 + 0.06)


def test_an_obstacle_on_the_line_makes_the_geodesic_go_round():
    obs = np.array([[5.0, 0.1]])  # just left of the line: going round on the right is shorter
    nav = NavigationFunction(np.array([10.0, 0.0]), obs, np.array([0.3]), 4.0, (0.0, 11.0), NAV)
    free = NavigationFunction(
        np.array([10.0, 0.0]), np.zeros((0, 2)), np.zeros(0), 4.0, (0.0, 11.0), NAV
    )
    v, v0 = nav.value(np.array([[0.0, 0.0]]))[0], free.value(np.array([[0.0, 0.0]]))[0]
    assert v > v0 + 0.05  # the detour is longer than the straight line
    vs, vd = nav.descent(3.0, 0.0)
    assert vs > 0 and vd < -0.2  # it steers off the line to the right, ahead of the obstacle
    assert nav.reachable_at(np.array([0.0, 0.0])) and not nav.reachable_at(np.array([5.0, 0.0]))


def test_grid_distance_is_the_metric_of_the_free_grid():
    """Dijkstra over a free 16-connected grid from one cell gives exactly grid_distance_m."""
    g = 0.05
    nav = NavigationFunction(
        np.array([10.0, 0.0]),
        np.zeros((0, 2)),
        np.zeros(0),
        20.0,
        (0.0, 11.0),
        dataclasses.replace(NAV, row_hard_m=0.0, row_soft_m=0.0, cell_m=g),
    )
    S, D = nav.grid.centres()
    want = grid_distance_m(S - 10.0, D - 0.0)
    assert np.abs(nav.values - want).max() < 1e-9
    # straight along the axes, the diagonals and the knight's moves; between them at most 2.7 %
    assert grid_distance_m(3.0, 0.0) == pytest.approx(3.0)
    assert grid_distance_m(-2.0, 2.0) == pytest.approx(math.hypot(2.0, 2.0))
    assert grid_distance_m(2.0, -1.0) == pytest.approx(math.sqrt(5.0))
    ang = np.linspace(0.0, 2 * math.pi, 721)
    ratio = grid_distance_m(np.cos(ang), np.sin(ang))
    assert ratio.min() >= 1.0 - 1e-12 and ratio.max() < 1.0275  # 2.7 %


@pytest.mark.parametrize("with_obstacles", [False, True])
def test_a_window_short_of_the_goal_has_the_field_of_a_grid_reaching_it(with_obstacles):
    """The controller's window on a long row: the goal 52 m beyond its end. Its field is the
    field of one grid from the window's start to the goal (values and descent), so the robot
    is led back to the goal's line far from the goal as it is near it."""
    goal = np.array([60.0, 0.5])
    obs = np.array([[3.0, 0.4], [5.5, -0.8]]) if with_obstacles else np.zeros((0, 2))
    radii = np.full(len(obs), 0.3)
    win = NavigationFunction(goal, obs, radii, 4.0, (0.0, 8.0), NAV)
    full = NavigationFunction(goal, obs, radii, 4.0, (0.0, 61.0), NAV)
    ns = win.grid.ns
    S, D = win.grid.centres()
    inner = win.reachable & (np.abs(D) <= 2.0 - NAV.row_soft_m)  # away from the rows' costs
    assert np.abs(win.values - full.values[:ns])[inner].max() < 1e-9
    # the descent reads a circle of look-ahead radius: equal up to that far from the end
    keep = ns - 1 - int(round(NAV.lookahead_m / NAV.cell_m))
    assert np.array_equal(win._flow_s[:keep], full._flow_s[:keep])
    assert np.array_equal(win._flow_d[:keep], full._flow_d[:keep])
    if not with_obstacles:  # off the goal's line, the descent turns back toward it
        for d in (-1.0, -0.3, 1.2):
            vs, vd = win.descent(6.0, d)
            assert vs > 0.9 and np.sign(vd) == np.sign(goal[1] - d) and abs(vd) > 0.1


def test_rolled_out_far_from_the_goal_the_path_returns_to_its_line():
    """A robot 0.8 m off the line of a goal 800 m away, in the controller's 32 m window:
    back within one cell of the line in a few metres, and it stays there."""
    fp = FieldPlanner("improved-plus", PAPER_FIELD, 3.3, (949.0, 0.0), s_range=(148.0, 180.0))
    path = fp.rollout(np.array([150.0, 0.8]), 200, heading0_rad=0.0, check_stall=False).path
    back = np.flatnonzero(np.abs(path[:, 1]) < NAV.cell_m)
    assert len(back) and path[back[0], 0] - 150.0 < 6.0
    assert np.abs(path[back[0] :, 1]).max() < NAV.cell_m


def test_windowed_rollout_matches_the_full_plan():
    obs = np.array([[4.0, -0.2], [6.5, 0.5], [9.0, 1.0], [11.5, -0.6]])  # paper field 3
    p = PAPER_FIELD
    full = plan("improved-plus", p, 4.0, (0.0, 0.0), (20.0, 0.0), obs)
    s, d, th, n = 0.0, 0.0, 0.0, 0
    clear = math.inf
    while math.hypot(s - 20.0, d) > p.goal_tolerance_m and n < 400:
        fp = FieldPlanner("improved-plus", p, 4.0, (20.0, 0.0), obs, s_range=(s - 1, s + 8))
        th = fp.heading(s, d, th)
        s, d, n = s + p.step_m * math.cos(th), d + p.step_m * math.sin(th), n + 1
        clear = min(clear, float(np.hypot(*(obs - [s, d]).T).min()))
    assert full.success and abs(n - full.steps) <= 3
    assert clear >= 0.3


def test_a_long_lane_planned_in_windows_is_the_path_of_one_grid():
    """plan(window_m=30) on a 60 m lane with paper field 1's obstacles: four windows of the
    grid, half of each driven, give the path of one grid over the whole lane."""
    obs = np.array([[4.0, 0.6], [8.0, -0.8], [12.0, 0.5], [16.0, -1.0]])
    radii = np.full(4, 0.45)
    args = ("improved-plus", PAPER_FIELD, 3.3, (0.0, 0.0), (60.0, 0.0), obs, radii)
    full, win = plan(*args), plan(*args, window_m=30.0)
    assert full.success and win.success and win.steps == full.steps
    assert np.abs(win.path - full.path).max() < 1e-9
    assert win.s_total_m == pytest.approx(full.s_total_m)
    assert plan(*args, window_m=60.0).path.tobytes() == full.path.tobytes()  # one window

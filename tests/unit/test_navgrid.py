"""The navigation function of improved-plus: geodesic values, windows, descent."""

import math

import numpy as np

from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.planning.apf import FieldPlanner, plan
from mower_ctl.planning.navgrid import NavigationFunction, NavParams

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


def test_window_with_the_goal_beyond_it():
    goal = np.array([60.0, 0.5])
    nav = NavigationFunction(goal, np.zeros((0, 2)), np.zeros(0), 4.0, (0.0, 8.0), NAV)
    for s, d in [(1.0, 0.0), (4.0, -1.0), (7.0, 1.2)]:
        vs, vd = nav.descent(s, d)
        want = math.atan2(goal[1] - d, goal[0] - s)
        assert abs(math.atan2(vd, vs) - want) < math.radians(8)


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

"""The randomized benchmark: layout rules, the solvability search, improved-plus's goal."""

import numpy as np
import pytest

from mower_ctl.config.planner import PAPER_SIM
from mower_ctl.planning.apf import plan
from mower_ctl.planning.navgrid import solvable
from mower_ctl.planning.random_lanes import random_layout, solvable_layouts


def test_layout_rules():
    rng = np.random.default_rng(0)
    for _ in range(200):
        lay = random_layout(rng)
        o = lay.obstacles
        assert 4 <= len(o) <= 10
        assert np.all((o[:, 0] >= 2) & (o[:, 0] <= 18) & (np.abs(o[:, 1]) <= 1.6))
        d = np.hypot(*(o[:, None] - o[None]).transpose(2, 0, 1))
        assert d[~np.eye(len(o), dtype=bool)].min() >= 0.5
        assert lay.start[0] == 0 and lay.goal[0] == 20 and lay.start[1] == lay.goal[1]
        assert abs(lay.start[1]) <= 0.5


def test_solvability_search():
    s, g = np.array([0.0, 0.0]), np.array([20.0, 0.0])
    assert solvable(s, g, np.zeros((0, 2)), 4.0)
    # a wall of obstacles across the lane, 0.5 m apart: gaps of 0.5 < 2 x 0.3 -> blocked
    wall = np.array([[10.0, d] for d in np.arange(-1.75, 1.8, 0.5)])
    assert not solvable(s, g, wall, 4.0)
    # open one gap of 1.0 m: solvable again
    assert solvable(s, g, np.delete(wall, 4, axis=0), 4.0)
    # the only gap is next to a row: d in [-1.8, -1.7] keeps 0.3 m from the centre at -1.4
    edge = np.array([[10.0, d] for d in np.arange(-1.4, 1.7, 0.5)])  # -1.4 .. 1.6
    assert solvable(s, g, edge, 4.0)
    assert not solvable(s, g, edge, 4.0, row_margin_m=0.35)  # rows now at +-1.65
    assert not solvable(s, g, np.vstack([edge, [[10.0, -1.75]]]), 4.0)


def test_solvable_stream_is_deterministic():
    a, na = solvable_layouts(5, seed=11)
    b, nb = solvable_layouts(5, seed=11)
    assert na == nb and all(
        np.array_equal(x.obstacles, y.obstacles) for x, y in zip(a, b, strict=True)
    )


# The goal (at least 99 % success) on the first 100 solvable layouts of seed 1; the long run,
# 500 per seed and more seeds, is bench/bench_random_lanes.py
@pytest.mark.timeout(120)
def test_improved_plus_goal_on_100_solvable_layouts_seed_1():
    layouts, _ = solvable_layouts(100, seed=1)
    fails = []
    for lay in layouts:
        r = plan(
            "improved-plus",
            PAPER_SIM,
            4.0,
            lay.start,
            lay.goal,
            lay.obstacles,
            np.full(len(lay.obstacles), 0.1),
        )
        if not r.success:
            fails.append(r.reason)
        else:
            assert r.min_clearance_m >= 0.1
    assert len(layouts) == 100
    assert len(fails) <= 1, fails  # at least 99 % success

"""Outcomes of the six paper scenarios (docs/planner.md: what a faithful implementation reaches)."""

import numpy as np
import pytest

from mower_base.scenario import PAPER_SCENARIOS, paper_scenario_path
from mower_ctl.cli import plan_scenario
from mower_ctl.config import load_scenario


@pytest.fixture(scope="module")
def results():
    out = {}
    for name in PAPER_SCENARIOS:
        sc = load_scenario(paper_scenario_path(name))
        out[name] = (
            sc,
            {
                r.method: r
                for r in plan_scenario(
                    sc, ["improved", "traditional", "traditional-m1", "improved-plus"]
                )
            },
        )
    return out


def test_traditional_succeeds_in_sim_1(results):
    r = results["paper_sim_1"][1]["traditional"]
    assert r.success and r.reason == "success"
    assert 21.0 < r.s_total_m < 22.2  # docs/planner.md: about 21.6; the paper 21.72
    assert r.omega_max_deg_per_step > 30  # oscillates (paper: 72.8)


def test_traditional_crosses_the_tree_row_in_sim_3(results):
    r = results["paper_sim_3"][1]["traditional"]
    assert not r.success and r.reason == "boundary_collision"
    assert r.path[-1, 1] <= -2.0  # through the right-hand row at d = -L/2
    assert 11.0 < r.path[-1, 0] < 14.0  # docs/planner.md: at about s = 12.4


@pytest.mark.parametrize(
    "name, expect", [("paper_sim_1", 21.2), ("paper_sim_2", 20.8), ("paper_sim_3", 20.7)]
)
def test_improved_succeeds_in_the_simulations(results, name, expect):
    sc, res = results[name]
    r = res["improved"]
    assert r.success, r.reason
    assert r.s_total_m == pytest.approx(expect, abs=0.3)  # docs/planner.md: independent
    assert np.hypot(*(r.path[-1] - sc.goal)) <= sc.planner.goal_tolerance_m
    assert r.min_clearance_m > 0.1  # never touches an obstacle disc
    assert np.abs(r.path[:, 1]).max() < 2.0


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_improved_plus_meets_its_goal(results, name):
    sc, res = results[name]
    r = res["improved-plus"]
    paper = sc.paper["improved"]
    assert r.success, r.reason
    assert r.s_total_m <= paper.s_total_m
    assert r.omega_max_deg_per_step <= paper.omega_max
    assert r.min_clearance_m >= 0.3
    assert np.abs(r.path[:, 1]).max() <= 2.0 - 0.2


def test_paths_are_fixed_steps(results):
    for _, res in results.values():
        for r in res.values():
            steps = np.hypot(*np.diff(r.path, axis=0).T)
            assert np.allclose(steps, steps[0])
            assert r.s_total_m == pytest.approx(r.steps * steps[0])

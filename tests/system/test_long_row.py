"""Lockstep system test: a long row stays on the lane (issue 14, safety item 5).

Paper field 1's four obstacles in the first 16 m, then a free lane to a goal at 70 m, beyond
the navigation grid's 30 m window and its margin (the hour-long run: bench/bench_soak.py).
Through the real drivers (UDP, ptys, CAN), as tests/system/test_sim_controller.py.

The bound after the obstacles, 0.05 m from the lane centre: one navigation grid cell
(``plus_grid_m``), a third of the 0.15 m the field tests allow from the reference (the paper's
field tolerance: 0.137 m). What remains on a straight free lane is the RTK error the fused pose
carries (1.5 cm sigma in the simulator; up to 2.5 cm seen) and the drives' one-rpm command
resolution (0.016 m/s per wheel: heading errors below about 0.4 deg change no command). Before
the fix the robot drifted on a heading it could not correct, the plan drifting with it:
0.5 m off the centre at 100 m, 1.17 m (held by the row's soft margin) at 190 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public

pytestmark = pytest.mark.timeout(400)
CFG = load_config(DEFAULT_CONFIG)
ROW_M = 72.0
GOAL_S_M = 70.0
AFTER_OBSTACLES_S_M = 20.0  # where paper field 1 ends: its last obstacle is at 16 m
CENTRE_BOUND_M = 0.05


def test_a_long_row_stays_on_the_lane_centre_after_the_obstacles():
    base = load_scenario(paper_scenario_path("paper_field_1"))
    sc = dataclasses.replace(
        base,
        name="long row",
        goal=(GOAL_S_M, 0.0),
        world=dataclasses.replace(base.world, row_length_m=ROW_M),
    )
    assert GOAL_S_M - sc.start[0] > CFG.control.horizon_m + 30.0  # the goal beyond the window
    s = SimRun(sc, CFG).run()
    assert s["success"], public(s)
    assert s["collisions"] == [] and s["row_crossings"] == 0
    assert s["max_deviation_m"] <= 0.15  # from the offline reference, as the field tests
    true_sd, fused_sd = s["_true_sd"], s["_fused_sd"]
    after = true_sd[:, 0] >= AFTER_OBSTACLES_S_M
    assert after.sum() > 0.8 * (GOAL_S_M - AFTER_OBSTACLES_S_M) / CFG.control.cruise_mps * 50
    worst = float(np.abs(true_sd[after, 1]).max())
    assert worst < CENTRE_BOUND_M, f"true path {worst:.3f} m off the lane centre"
    # the controller's belief stays on the lane too (the estimate did not drift)
    believed = fused_sd[fused_sd[:, 0] >= AFTER_OBSTACLES_S_M]
    assert float(np.abs(believed[:, 1]).max()) < CENTRE_BOUND_M

"""A pass's end against the LiDAR's trunks: agreement, a row longer, a last tree not there."""

from __future__ import annotations

import numpy as np

from mower_ctl.config import Config
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission
from mower_ctl.mission.rowend import row_end_disagreement

TOL = Config().mission.row_end_tolerance_m


def _setup():
    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec(row_length_m=12.0)), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    p = next(q for q in plan.passes if q.forward)
    return p, p.end_pose()[:2]


def _members(lane, rng, extra=(), drop_last=False):
    pts = []
    for row in (lane.right, lane.left):
        t = row.trees_enu_m
        if drop_last:
            t = t[:-1]
        pts.append(t + rng.normal(0, 0.05, t.shape))  # cluster centres jitter
    return np.vstack([*pts, *extra])


def test_the_lidars_trunks_agree_with_the_map():
    p, end = _setup()
    rng = np.random.default_rng(1)
    assert row_end_disagreement(_members(p.lane, rng), p.lane, True, end, TOL) is None


def test_a_row_that_goes_on_beyond_the_map_is_a_mismatch_naming_it():
    p, end = _setup()
    rng = np.random.default_rng(2)
    f = p.lane.frame
    beyond = np.array([f.to_enu(p.lane.length_m + 2.0, p.lane.d_at("left", p.lane.length_m))])
    why = row_end_disagreement(_members(p.lane, rng, [beyond]), p.lane, True, end, TOL)
    want = f"row_end_mismatch: row {p.lane.left.id} goes on 2.00 m beyond"
    assert why is not None and want in why


def test_a_last_tree_the_lidar_does_not_see_is_a_mismatch():
    p, end = _setup()
    rng = np.random.default_rng(3)
    why = row_end_disagreement(_members(p.lane, rng, drop_last=True), p.lane, True, end, TOL)
    assert why is not None and "no trunk where the map's last tree stands" in why
    # far from the row's end nothing is judged
    start = p.start_pose()[:2]
    assert row_end_disagreement(np.zeros((0, 2)), p.lane, True, start, TOL) is None


def test_a_row_with_every_tree_missing_is_not_judged_and_the_other_still_is():
    """A map may mark every tree of a row missing (campaign orchard 178 of seed 1: short rows,
    three trees missing); the check crashed the loop on it (argmax of no trees)."""
    import dataclasses

    p, end = _setup()
    right = p.lane.right
    bare = dataclasses.replace(right, missing=tuple(range(right.tree_count)))
    assert len(bare.trees_enu_m) == 0
    lane = dataclasses.replace(p.lane, right=bare)
    rng = np.random.default_rng(4)
    left_only = p.lane.left.trees_enu_m + rng.normal(0, 0.05, p.lane.left.trees_enu_m.shape)
    assert row_end_disagreement(left_only, lane, True, end, TOL) is None
    why = row_end_disagreement(left_only[:-1], lane, True, end, TOL)
    assert why is not None and p.lane.left.id in why

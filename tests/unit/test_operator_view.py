"""The operator page's map and mowed track (mower_ctl/operator_view.py): what they hold,
in the local frame of the state's pose."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mower_base.robot import Outline
from mower_ctl.config import CONFIG_DIR, load_config
from mower_ctl.geo import RowFrame
from mower_ctl.mission.geomap import load_map
from mower_ctl.mission.plan import plan_mission
from mower_ctl.operator_view import CoverageTrack, block_map, lane_map, to_enu_points

BLOCK = CONFIG_DIR / "maps" / "example_block.geojson"


def test_the_track_keeps_a_point_every_step_while_the_blade_is_on():
    t = CoverageTrack(cut_width_m=0.6, step_m=0.25)
    for x in np.arange(0.0, 2.0001, 0.05):  # 2 m mowed
        t.add(float(x), 1.0, True)
    first = t.count
    assert first == 9  # 0, 0.25, ..., 2.0
    for x in np.arange(2.0, 3.0, 0.05):  # 1 m with the blade off: nothing
        assert not t.add(float(x), 1.0, False)
    assert t.count == first
    t.add(float("nan"), 1.0, True)  # no pose: nothing
    for x in np.arange(3.0, 4.0001, 0.05):  # on again: a second polyline
        t.add(float(x), 1.0, True)
    p = json.loads(t.payload_json(t.count, 12.0))
    assert p["cut_width_m"] == 0.6 and p["points"] == t.count == first + 5
    assert p["t_s"] == 12.0 and p["dropped"] == 0
    assert [len(tr) for tr in p["tracks"]] == [9, 5]
    assert p["tracks"][1][0] == [3.0, 1.0]
    steps = [math.dist(a, b) for tr in p["tracks"] for a, b in zip(tr, tr[1:], strict=False)]
    assert min(steps) >= 0.25 - 1e-9 and max(steps) < 0.25 + 0.05 + 1e-9
    # what the loop counted when it queued: the publisher sends no more than that
    early = json.loads(t.payload_json(first, 5.0))
    assert [len(tr) for tr in early["tracks"]] == [9] and early["points"] == first
    t.clear()
    assert t.count == 0 and json.loads(t.payload_json(first, 13.0))["tracks"] == []


def test_the_track_is_bounded_and_says_what_it_dropped():
    t = CoverageTrack(cut_width_m=0.6, step_m=0.25, max_points=10)
    for i in range(40):
        t.add(0.3 * i, 0.0, True)
    p = json.loads(t.payload_json(t.count, 1.0))
    assert p["points"] == 10 and p["dropped"] == 30 and len(p["tracks"][0]) == 10


def test_a_lanes_map_has_its_two_rows_their_trees_and_the_passes():
    rows = RowFrame((10.0, -5.0), 30.0)
    m = lane_map("mower1", (36.2, 117.1, 50.0), rows, 20.0, 3.0, 2.0,
                 [((0.0, 0.0), (20.0, 0.0))], Outline(), 0.6)  # fmt: skip
    assert m["datum"] == {"lat_deg": 36.2, "lon_deg": 117.1, "h_m": 50.0}
    assert m["boundary"] is None and [r["id"] for r in m["rows"]] == ["right", "left"]
    for r, d in zip(m["rows"], (-1.5, 1.5), strict=True):
        sd = np.array([rows.to_row(*p) for p in r["trees"]])
        assert len(sd) == 11 and np.allclose(sd[:, 1], d, atol=0.01)  # a tree every 2 m
        assert np.allclose(sd[:, 0], np.arange(11) * 2.0, atol=0.01)
    (p,) = m["passes"]
    assert rows.to_row(*p["start"]) == pytest.approx((0.0, 0.0), abs=0.01)
    assert rows.to_row(*p["end"]) == pytest.approx((20.0, 0.0), abs=0.01)
    json.dumps(m, allow_nan=False)


def test_a_blocks_map_is_its_plan():
    cfg = load_config(CONFIG_DIR / "sim.yaml")
    plan = plan_mission(load_map(BLOCK), cfg.mission, cfg.drives.track_width_m)
    m = block_map("mower1", plan, cfg.mission.outline, cfg.mission.cut_width_m)
    json.dumps(m, allow_nan=False)
    assert m["source"] == "example_block.geojson"
    # every tree that stands: the missing ones left out
    missing = sum(len(r.missing) for r in plan.map.rows)
    assert missing >= 1
    standing = sum(r.tree_count for r in plan.map.rows) - missing
    assert sum(len(r["trees"]) for r in m["rows"]) == standing
    assert len(m["boundary"]) == len(plan.map.boundary.polygon.exterior.coords) - 1
    assert [lane["id"] for lane in m["lanes"]] == [lane.id for lane in plan.lanes]
    assert len(m["passes"]) == len(plan.passes) and len(m["turns"]) == len(plan.turns)
    for mp, pp in zip(m["passes"], plan.passes, strict=True):
        assert m["lanes"][mp["lane_index"]]["id"] == mp["lane"] == pp.lane.id
        x, y, _ = pp.start_pose()
        assert math.dist(mp["start"], (x, y)) < 0.01
    # each turn joins the end of its pass to the start of the next
    for t, a, b in zip(m["turns"], m["passes"], m["passes"][1:], strict=False):
        assert math.dist(t[-1], b["start"]) < 1.5 and math.dist(t[0], a["end"]) < 1.5


def test_row_frame_points_go_to_enu_thinned_to_a_bound():
    rows = RowFrame((1.0, 2.0), 90.0)  # +s east
    sd = np.column_stack((np.linspace(0, 10, 101), np.zeros(101)))
    out = to_enu_points(rows, sd, 24)
    assert len(out) <= 24 and out[0] == [1.0, 2.0] and out[-1] == [11.0, 2.0]
    assert to_enu_points(rows, None, 24) == [] and to_enu_points(rows, sd[:0], 24) == []

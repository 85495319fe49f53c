"""The campaign's orchard generator: reproducible per (seed, index), within its bounds, every
orchard a map the planner accepts, obstacles where they were drawn; the fault mix."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter

import numpy as np
import pytest
import shapely

from mower_ctl.campaign import orchards as og
from mower_ctl.campaign.orchards import (
    DEFAULT_FAULT_MIX,
    draw_orchard,
    fault_mix_text,
    orchard_geojson,
    parse_fault_mix,
)
from mower_ctl.campaign.run import (
    START_CHECK_MARGIN_M,
    block_obstacles,
    cleared_at_start,
    fault_args,
    row_crossings,
)
from mower_ctl.config import load_config
from mower_ctl.config.lidar import blind_reach_m
from mower_ctl.geo import RowFrame
from mower_ctl.mission.blockgen import row_lines_sd
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission
from mower_ctl.sim import DEFAULT_CONFIG

MIX = parse_fault_mix(DEFAULT_FAULT_MIX)


def _in(x: float, bounds: tuple[float, float], slack: float = 0.006) -> bool:
    return bounds[0] - slack <= x <= bounds[1] + slack


def test_the_same_seed_and_index_give_the_same_orchard_whatever_was_drawn_before():
    first = draw_orchard(3, 5, MIX)
    for i in range(5):
        draw_orchard(3, i, MIX)
    again = draw_orchard(3, 5, MIX)
    assert again == first and again.describe() == first.describe()
    assert orchard_geojson(again) == orchard_geojson(first)
    others = [draw_orchard(3, i, MIX).describe() for i in range(6)]
    assert len({str(d) for d in others}) == 6  # each index its own orchard
    assert draw_orchard(4, 5, MIX).describe() != first.describe()  # and each seed


def test_orchards_stay_within_the_generators_bounds():
    for i in range(60):
        o = draw_orchard(1, i, MIX)
        s = o.spec
        assert s.lanes in og.LANES
        assert len(s.lane_width_m) == s.lanes and len(s.row_length_m) == s.lanes + 1
        assert all(_in(w, og.LANE_WIDTH_M) for w in s.lane_width_m)
        j = og.ROW_LENGTH_JITTER_M
        lo, hi = og.ROW_LENGTH_M
        assert all(_in(v, (lo - j, hi + j)) for v in s.row_length_m)
        assert all(abs(a) <= og.ROW_ANGLE_DEG for a in s.row_angle_deg)
        assert 0 <= s.bearing_deg <= 360
        assert _in(s.tree_spacing_m, og.TREE_SPACING_M)
        assert _in(s.trunk_radius_m, og.TRUNK_RADIUS_M, 0.0006)
        for row, gone in s.missing.items():
            trees = math.floor(s.row_length_m[row] / s.tree_spacing_m) + 1
            assert gone == sorted(set(gone)) and all(0 <= k < trees for k in gone)
        objects = [p for p in o.placed if p.kind == "object"]
        people = [p for p in o.placed if p.kind == "person"]
        assert len(objects) <= og.OBSTACLES and len(people) <= 1
        if o.canopy is not None:
            assert _in(o.canopy["crown_radius_m"], og.CROWN_RADIUS_M)
        if o.fault is not None:
            assert o.fault.kind in MIX and _in(o.fault.at_share, og.FAULT_AT_SHARE, 0.0006)


def test_the_draws_vary_every_dimension():
    ds = [draw_orchard(2, i, MIX) for i in range(80)]
    assert {o.spec.lanes for o in ds} == set(og.LANES)
    assert any(o.spec.missing for o in ds) and not all(o.spec.missing for o in ds)
    assert any(p.kind == "person" for o in ds for p in o.placed)
    assert any(p.kind == "object" for o in ds for p in o.placed)
    assert any(o.canopy is None for o in ds) and any(o.canopy is not None for o in ds)
    kinds = Counter(o.fault.kind if o.fault else "none" for o in ds)
    assert set(kinds) == set(MIX)
    assert np.std([o.spec.bearing_deg for o in ds]) > 60  # spread round the compass


def test_obstacles_lie_in_their_lanes_band_and_people_beside_a_trunk_line():
    for i in range(60):
        o = draw_orchard(5, i, MIX)
        lines = row_lines_sd(o.spec)
        s_lo = max(line[0, 0] for line in lines) + og.END_MARGIN_M
        s_hi = min(line[1, 0] for line in lines) - og.END_MARGIN_M
        for p in o.placed:
            right = og._trunk_d_m(lines[p.lane], p.s_m)
            left = og._trunk_d_m(lines[p.lane + 1], p.s_m)
            assert s_lo - 1e-3 <= p.s_m <= s_hi + 1e-3
            if p.kind == "object":
                assert right + og.TRUNK_MARGIN_M - 1e-3 <= p.d_m <= left - og.TRUNK_MARGIN_M + 1e-3
            else:
                inside = min(p.d_m - right, left - p.d_m)
                assert _in(inside, og.PERSON_FROM_TRUNKS_M, 1e-3)


@pytest.fixture(scope="module")
def campaign_cfg(tmp_path_factory):
    from mower_ctl.campaign.command import CAMPAIGN_OVERLAY

    p = tmp_path_factory.mktemp("cfg") / "campaign.yaml"
    p.write_text(open(DEFAULT_CONFIG, encoding="utf-8").read() + CAMPAIGN_OVERLAY)
    return load_config(p)


def test_every_orchard_is_a_map_the_planner_accepts_and_its_obstacles_stand_where_drawn(
    campaign_cfg,
):
    cfg = campaign_cfg
    for i in range(25):
        o = draw_orchard(1, i, MIX)
        m = map_from_geojson(orchard_geojson(o), f"orchard {i}")
        assert len(m.rows) == o.spec.lanes + 1
        plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
        assert len(plan.lanes) == o.spec.lanes and plan.passes
        block = RowFrame((0.0, 0.0), o.spec.bearing_deg)
        lane0 = plan.lanes[0].frame
        for p, ob in zip(o.placed, block_obstacles(o, plan), strict=True):
            want = block.to_enu(p.s_m, p.d_m)
            got = lane0.to_enu(*ob.at)
            assert math.dist(want, got) < 1e-3
            assert ob.kind == p.kind and ob.radius_m == p.radius_m
            assert plan.lanes[p.lane].polygon().contains(shapely.Point(got))


def test_fault_mix_parsing_names_what_is_wrong():
    assert parse_fault_mix("person=1,none=3") == {"none": 3.0, "person": 1.0}
    assert fault_mix_text(parse_fault_mix("person=1,none=3")) == "none=3,person=1"
    assert fault_mix_text(MIX) == DEFAULT_FAULT_MIX  # the default is written as it runs
    for bad, says in (
        ("person", "KIND=WEIGHT"),
        ("falling-tree=1", "KIND one of"),
        ("person=-1", "weight of person"),
        ("person=nan", "weight of person"),
        ("person=1,person=2", "given twice"),
        ("none=0,person=0", "at least one"),
    ):
        with pytest.raises(ValueError, match=says):
            parse_fault_mix(bad)


def test_the_mix_weights_the_faults_drawn():
    mix = parse_fault_mix("none=3,person=1,rtk-float=0")
    kinds = Counter(
        (o.fault.kind if o.fault else "none") for o in (draw_orchard(9, i, mix) for i in range(400))
    )
    assert kinds["rtk-float"] == 0
    assert 0.67 <= kinds["none"] / 400 <= 0.83  # 0.75 expected; 4 sigma is 0.087
    only = parse_fault_mix("drive-fault=1")
    assert all(draw_orchard(9, i, only).fault.kind == "drive-fault" for i in range(20))


def test_a_fault_starts_at_its_share_of_the_planned_time_and_a_drive_fault_is_reset():
    o = draw_orchard(9, 0, parse_fault_mix("drive-fault=1"))
    (f,), resets = fault_args(o, 200.0)
    assert f.kind == "drive-fault"
    assert f.t_s == pytest.approx(o.fault.at_share * 200.0, abs=0.01)
    assert f.duration_s == o.fault.lasts_s
    assert resets == (pytest.approx(f.t_end_s + 2.0),)
    o = dataclasses.replace(o, fault=dataclasses.replace(o.fault, kind="person"))
    (f,), resets = fault_args(o, 100.0)
    assert f.kind == "person" and resets == ()
    assert fault_args(dataclasses.replace(o, fault=None), 100.0) == ((), ())


def test_row_crossings_count_the_path_across_a_trunk_line_not_beyond_the_rows_ends(
    campaign_cfg,
):
    o = draw_orchard(1, 0, MIX)
    plan = plan_mission(
        map_from_geojson(orchard_geojson(o)),
        campaign_cfg.mission,
        campaign_cfg.drives.track_width_m,
    )
    lane = plan.lanes[0]
    f, mid = lane.frame, lane.length_m / 2
    d_r, d_l = lane.d_at("right", mid), lane.d_at("left", mid)
    inside = f.to_enu((mid), (d_r + d_l) / 2)
    outside = f.to_enu(mid, d_r - 0.5)
    assert row_crossings(plan, np.array([inside, outside])) == 1
    assert row_crossings(plan, np.array([inside, outside, inside])) == 2
    beyond = [f.to_enu(lane.length_m + 1.0, d) for d in (d_r - 0.5, (d_r + d_l) / 2)]
    assert row_crossings(plan, np.array(beyond)) == 0
    along = [f.to_enu(s, (d_r + d_l) / 2) for s in (0.0, lane.length_m)]
    assert row_crossings(plan, np.array(along)) == 0


def test_the_start_check_clears_the_objects_the_lidar_cannot_see_from_the_start(campaign_cfg):
    """An object nearer the sensor at the first pass's start than the lowest beam's reach over
    its height (and the margin) is in no scan: the campaign's operator moves it away before the
    start. One beyond it stays, as does a person at the same place (tall: seen)."""
    cfg = campaign_cfg
    o = next(o for o in (draw_orchard(1, i, MIX) for i in range(50)) if o.spec.lanes == 1)
    plan = plan_mission(map_from_geojson(orchard_geojson(o), "o"), cfg.mission,
                        cfg.drives.track_width_m)  # fmt: skip
    first = plan.passes[0]
    block = RowFrame((0.0, 0.0), o.spec.bearing_deg)
    x0, y0 = first.frame.to_enu(*first.start_sd)
    x1, y1 = first.frame.to_enu(*first.end_sd)
    yaw = math.atan2(y1 - y0, x1 - x0)
    sensor = np.array([x0, y0]) + cfg.lidar.mount.x_m * np.array([math.cos(yaw), math.sin(yaw)])
    h, r = 0.35, 0.11
    reach = blind_reach_m(cfg.lidar.model, cfg.lidar.mount, h)
    assert 1.5 < reach < 3.0  # a VLP-16 0.9 m up: about 2 m for a knee-high box
    mount = cfg.lidar.mount  # straight lines: the ground hit at 0 m, nothing above the sensor
    ground = blind_reach_m(cfg.lidar.model, mount, 0.0)
    assert reach == pytest.approx(ground * (1 - h / mount.z_m))
    assert ground == pytest.approx(mount.z_m / math.tan(math.radians(15.0)), rel=1e-3)
    assert blind_reach_m(cfg.lidar.model, mount, mount.z_m + 0.1) == 0.0

    def ahead(edge_m: float, kind: str = "object", height: float = h) -> og.Placed:
        x, y = sensor + (edge_m + r) * np.array([math.cos(yaw), math.sin(yaw)])
        s_m, d_m = block.to_row(x, y)
        return og.Placed(kind, 0, float(s_m), float(d_m), r, height, "box")

    near = reach + START_CHECK_MARGIN_M - 0.2
    far = reach + START_CHECK_MARGIN_M + 0.2
    placed = (ahead(near), ahead(far), ahead(near, "person", 1.7), ahead(0.5, height=1.0))
    o2 = dataclasses.replace(o, placed=placed)
    assert cleared_at_start(o2, plan, cfg) == {0}  # a 1 m object 0.5 m off is seen: kept
    kept = block_obstacles(o2, plan, cleared_at_start(o2, plan, cfg))
    assert [ob.kind for ob in kept] == ["object", "person", "object"]


def test_a_stall_is_30_s_standing_for_the_same_reasons_and_a_change_starts_it_again():
    from mower_ctl.campaign.run import STALL_M, STALL_S, StallWatch

    w = StallWatch()
    assert not w.stalled(0.0, 0.0, 0.0, "PAUSED gnss_lost")
    assert not w.stalled(0.1, 0.0, STALL_S - 0.5, "PAUSED gnss_lost")  # crept, not moved
    # the fix came back 29.5 s in: a fresh 30 s to resume, not a stall 0.5 s later
    assert not w.stalled(0.1, 0.0, STALL_S - 0.5, "PAUSED ")
    assert not w.stalled(0.1, 0.0, STALL_S + 0.5, "PAUSED ")
    assert w.stalled(0.1, 0.0, 2 * STALL_S - 0.4, "PAUSED ")  # then standing on: stalled
    w = StallWatch()
    assert not w.stalled(0.0, 0.0, 0.0, "PAUSED person_ahead")
    assert not w.stalled(STALL_M + 0.01, 0.0, STALL_S, "PAUSED person_ahead")  # it moved
    assert w.stalled(STALL_M, 0.0, 2 * STALL_S, "PAUSED person_ahead")

"""The block's plan: passes per lane, Dubins turns, turn types, order, and what a turn may do."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import Point, Polygon

from mower_base.params import ConfigError
from mower_ctl.config.control import MissionConfig
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.dubins import dubins_paths
from mower_ctl.mission.geomap import load_map, map_from_geojson
from mower_ctl.mission.lanes import derive_lanes
from mower_ctl.mission.plan import lane_tracks, plan_mission, plan_summary
from mower_ctl.mission.turns import effective_radius_m, mitre_offset
from tests.datafiles import data_file

TRACK_M = 0.6
angle = st.floats(-math.pi, math.pi)
coord = st.floats(-8, 8)


@settings(max_examples=300, deadline=None)
@given(coord, coord, angle, coord, coord, angle, st.floats(0.2, 3.0))
def test_every_dubins_word_ends_at_the_goal_pose_and_the_first_is_shortest(x0, y0, a, x1, y1, b, r):
    paths = dubins_paths((x0, y0, a), (x1, y1, b), r)
    assert paths, "a CCC or CSC word always exists"
    lengths = [p.length_m for p in paths]
    assert lengths == sorted(lengths)
    for p in paths:
        x, y, th = p.end()
        assert math.hypot(x - x1, y - y1) < 1e-6
        assert abs(math.remainder(th - b, 2 * math.pi)) < 1e-6
        s = p.sample(0.05)
        step = np.hypot(*np.diff(s[:, :2], axis=0).T)
        assert step.max() <= 0.05 + 1e-9
        # chords of the arcs: shorter by at most (step / r)^2 / 24
        assert step.sum() == pytest.approx(p.length_m, rel=(0.05 / r) ** 2 / 24 + 1e-9)
        assert np.abs(s[:, 3]).max() <= 1 / r + 1e-12  # never tighter than the radius


def test_a_u_turn_between_passes_two_radii_apart_is_half_a_circle():
    p = dubins_paths((0.0, 0.0, 0.0), (0.0, 2.0, math.pi), 1.0)[0]
    assert p.word == "LSL" and p.length_m == pytest.approx(math.pi, abs=1e-9)


def _plan(spec=None, **mission):
    m = map_from_geojson(block_geojson(spec or BlockSpec()), "block")
    return m, plan_mission(m, dataclasses.replace(MissionConfig(), **mission), TRACK_M)


def test_passes_cover_the_mowable_band_of_every_lane_with_the_overlap():
    m = load_map(data_file("maps", "good_block.geojson"))
    cfg = MissionConfig()
    step = cfg.cut_width_m - cfg.overlap_m
    for lane in derive_lanes(m):
        tracks = lane_tracks(lane, cfg)
        for k, end in ((0, "near_d_m"), (1, "far_d_m")):
            d = [getattr(t, end) for t in tracks]
            band = (
                lane.d_right_m[k] + cfg.trunk_clearance_m,
                lane.d_left_m[k] - cfg.trunk_clearance_m,
            )
            e = cfg.edge_overlap_m
            assert d[0] - cfg.cut_width_m / 2 == pytest.approx(band[0] - e)
            assert d[-1] + cfg.cut_width_m / 2 == pytest.approx(band[1] + e)
            assert max(np.diff(d)) <= step + 1e-9
        # fewer passes would leave a gap where the lane is widest
        widest = (
            max(lane.d_left_m[k] - lane.d_right_m[k] for k in (0, 1)) - 2 * cfg.trunk_clearance_m
        )
        assert (len(tracks) - 2) * step + cfg.cut_width_m < widest + 2 * cfg.edge_overlap_m


def test_each_pass_has_its_lanes_row_frame_driven_both_ways():
    m, plan = _plan()
    for p in plan.passes:
        yaw = p.frame.yaw_rad
        x0, y0, h = p.start_pose()
        assert abs(math.remainder(h - yaw, 2 * math.pi)) < math.radians(2)
        lane_yaw = p.lane.frame.yaw_rad
        assert (
            abs(math.remainder(yaw - lane_yaw - (0 if p.forward else math.pi), 2 * math.pi)) < 1e-9
        )
        o = MissionConfig().pass_overrun_m
        assert p.start_sd[0] == -o and p.end_sd[0] == pytest.approx(p.lane.length_m + o)
    forward = [p.forward for p in plan.passes]
    assert forward == [k % 2 == 0 for k in range(len(forward))]
    assert sorted(p.track for p in plan.passes) == list(range(len(plan.passes)))


def test_close_passes_make_omegas_in_boustrophedon_and_the_plan_skips_to_u_turns():
    # passes 0.5 m apart, radius 0.8 m: neighbours need an omega, every third one a U-turn
    m, plan = _plan(BlockSpec(lanes=3, lane_width_m=3.0, row_length_m=12.0))
    b = plan.boustrophedon
    assert {t.type for t in b.turns} >= {"omega"}
    s = plan_summary(plan)
    assert s["non_working_m"] < s["boustrophedon_non_working_m"] * 0.85
    assert sum(t.type == "u-turn" for t in plan.turns) > sum(t.type == "u-turn" for t in b.turns)
    # each turn's type agrees with the gap it bridges
    for a, c, t in zip(plan.passes, plan.passes[1:], plan.turns, strict=False):
        gap = math.dist(a.end_pose()[:2], c.start_pose()[:2])
        if t.type == "u-turn":
            assert gap >= 2 * plan.radius_m - 0.3
        else:
            assert gap < 2 * plan.radius_m + 0.3


def _swept(t, outline):
    def rect(x, y, yaw):
        c, s = math.cos(yaw), math.sin(yaw)
        pts = [
            (-outline.rear_m, -outline.half_width_m),
            (outline.front_m, -outline.half_width_m),
            (outline.front_m, outline.half_width_m),
            (-outline.rear_m, outline.half_width_m),
        ]
        return Polygon([(x + c * a - s * b, y + s * a + c * b) for a, b in pts])

    return shapely.unary_union([rect(*q[:3]) for q in t.poses])


@pytest.mark.parametrize("pivot", [False, True])
def test_turns_stay_inside_the_boundary_and_headland_clear_of_trunks_and_keepouts(pivot):
    spec = BlockSpec(
        lanes=3,
        lane_width_m=(3.0, 3.4, 3.0),
        row_length_m=(12, 11, 12, 10),
        row_angle_deg=(0, 1.5, 0, -1),
        missing={1: [5]},
        keepouts_sd=(((12.5, 9.6), (14.5, 9.6), (14.5, 11.0), (12.5, 11.0)),),
    )
    m, plan = _plan(spec, allow_pivot=pivot)
    cfg = MissionConfig()
    trunks = shapely.unary_union(
        [Point(*t).buffer(r.trunk_radius_m, 32) for r in m.rows for t in r.trees_enu_m]
    )
    keep = m.keepouts[0].polygon
    room = m.boundary.polygon
    for t in plan.turns:
        sw = _swept(t, cfg.outline)
        assert room.contains(sw)
        assert room.exterior.distance(sw) >= cfg.turn_clearance_m - 0.02
        assert sw.distance(trunks) >= cfg.turn_clearance_m - 0.02  # outline checked every 0.15 m
        assert sw.distance(keep) >= cfg.turn_clearance_m - 0.02
        assert t.headland_depth_m <= spec.headland_m
        # it leaves and enters aligned with the passes
        assert np.abs(np.diff(t.poses[:2, 2])).max() < 1e-9


def test_no_planned_turn_reverses_the_inner_wheel_unless_pivots_are_allowed():
    cfg = MissionConfig()
    _, plan = _plan(BlockSpec(lanes=2, lane_width_m=3.0))
    v = cfg.turn_speed_mps
    inner = [t.inner_wheel_min_mps(v, TRACK_M) for t in [*plan.turns, *plan.boustrophedon.turns]]
    assert min(inner) >= cfg.inner_wheel_min_mps - 1e-9
    _, pivots = _plan(BlockSpec(lanes=2, lane_width_m=3.0), allow_pivot=True)
    kinds = {t.type for t in [*pivots.turns, *pivots.boustrophedon.turns]}
    assert "pivot" in kinds
    assert min(t.inner_wheel_min_mps(v, TRACK_M) for t in pivots.boustrophedon.turns) < 0


def test_the_inner_wheel_speed_sets_the_smallest_radius():
    cfg = dataclasses.replace(
        MissionConfig(), turn_radius_m=0.1, turn_speed_mps=0.4, inner_wheel_min_mps=0.2
    )
    r = effective_radius_m(cfg, TRACK_M)
    assert r == pytest.approx(0.3 / (1 - 0.5))
    assert 0.4 * (1 - TRACK_M / 2 / r) == pytest.approx(0.2)


def test_a_headland_too_shallow_for_any_turn_is_a_clear_error():
    spec = BlockSpec(headland_m=0.6)
    m = map_from_geojson(block_geojson(spec), "shallow.geojson")
    with pytest.raises(ConfigError, match=r"shallow.geojson: from lane R\d-R\d pass \d+ to lane"):
        plan_mission(m, MissionConfig(), TRACK_M)


def test_a_lane_too_narrow_for_one_pass_is_a_clear_error():
    m = map_from_geojson(block_geojson(BlockSpec(lane_width_m=1.6)), "narrow")
    wide_blade = dataclasses.replace(MissionConfig(), cut_width_m=1.0)
    with pytest.raises(ConfigError, match="lane R1-R2: 1.60 m wide, too narrow"):
        plan_mission(m, wide_blade, TRACK_M)


def test_the_summary_has_the_keys_the_cli_promises():
    _, plan = _plan()
    s = json.loads(json.dumps(plan_summary(plan)))
    assert {"lanes", "turns", "working_m", "non_working_m", "boustrophedon_non_working_m"} <= set(s)
    assert sum(lane["passes"] for lane in s["lanes"]) == len(s["passes"]) == len(s["turns"]) + 1
    assert all({"id", "passes", "length_m"} <= set(lane) for lane in s["lanes"])
    assert all({"type", "length_m"} <= set(t) for t in s["turns"])
    assert s["working_m"] == pytest.approx(sum(p["length_m"] for p in s["passes"]), abs=0.01)


def test_the_order_bound_is_an_assignment_of_successors_below_every_order():
    from mower_ctl.mission.plan import order_lower_bound_m

    inf = math.inf
    line = np.array([[inf, 1, 2, 3], [1, inf, 1, 2], [2, 1, inf, 1], [3, 2, 1, inf]], float)
    assert order_lower_bound_m(line, line) == pytest.approx(3.0)  # 0-1-2-3, the best path
    # two tight pairs far apart: the bound closes one pair on itself (a loop: 1 + 1) and
    # runs the other into the path's ends (1), below the best path (1 + 10 + 1)
    pairs = np.array([[inf, 1, 10, 10], [1, inf, 10, 10], [10, 10, inf, 1], [10, 10, 1, inf]])
    assert order_lower_bound_m(pairs, pairs) == pytest.approx(3.0)
    # the shorter of the two headlands' turns counts
    assert order_lower_bound_m(line + 5.0, line) == pytest.approx(3.0)
    m = map_from_geojson(block_geojson(BlockSpec(lanes=3)), "b")
    cfg = MissionConfig()
    plan = plan_mission(m, cfg, 0.5)
    assert 0.0 < plan.order_bound_m <= plan.plan.non_working_m + 1e-6
    assert plan.order_bound_m <= plan.boustrophedon.non_working_m + 1e-6
    assert plan_summary(plan)["non_working_bound_m"] == pytest.approx(plan.order_bound_m, abs=1e-3)


def test_every_mission_parameter_that_moves_the_plan_changes_its_digest():
    """The digest stands for the plan (a resumed block's record and a recording's replay are
    checked against it): each number of MissionConfig changed by 10 % (a flag flipped) that
    moves a pass or a turn must change it. edge_overlap_m moved the passes and was missing."""
    from mower_ctl.mission.plan import plan_digest

    m = map_from_geojson(block_geojson(BlockSpec(lanes=3, lane_width_m=3.6)), "b")
    base_cfg = MissionConfig()
    base = plan_mission(m, base_cfg, 0.6)

    def shape(plan):
        passes = [(p.lane.id, p.start_sd, p.end_sd) for p in plan.passes]
        turns = [(t.type, round(t.length_m, 9)) for t in plan.turns]
        return passes, turns

    moved = []
    for f in dataclasses.fields(MissionConfig):
        v = getattr(base_cfg, f.name)
        if isinstance(v, bool):
            new = not v
        elif isinstance(v, int | float):
            new = type(v)(v * 1.1) if v else type(v)(0.05)
        else:
            continue
        try:
            cfg = dataclasses.replace(base_cfg, **{f.name: new})
            plan = plan_mission(m, cfg, 0.6)
        except (ConfigError, ValueError):
            continue
        if shape(plan) != shape(base):
            moved.append(f.name)
            assert plan_digest(m, cfg, 0.6) != base.digest, f"{f.name} moves the plan"
    assert {"cut_width_m", "edge_overlap_m", "turn_radius_m"} <= set(moved)


def test_the_digest_holds_every_mission_parameter_the_plan_reads():
    """What plan_mission reads of the mission configuration, recorded through a proxy, is in
    the digest (DIGEST_KEYS, and the outline): a parameter added to the planning later and
    not to the digest fails here, whether or not a 10 % change happens to move this block."""
    from mower_ctl.mission.plan import DIGEST_KEYS

    read = set()

    class Reading:
        def __init__(self, cfg):
            self._cfg = cfg

        def __getattr__(self, name):
            read.add(name)
            return getattr(self._cfg, name)

    m = map_from_geojson(block_geojson(BlockSpec(lanes=3, lane_width_m=3.6)), "b")
    plan = plan_mission(m, Reading(MissionConfig()), 0.6)
    assert plan.passes and read
    assert read <= set(DIGEST_KEYS) | {"outline"}, read - set(DIGEST_KEYS)


def _mitred_area(ring: np.ndarray, w: float) -> float:
    """A convex polygon grown by ``w`` with mitred corners: A + P w + w^2 sum tan(phi / 2)."""
    pts = ring[:-1]
    edges = np.roll(pts, -1, axis=0) - pts
    heading = np.arctan2(edges[:, 1], edges[:, 0])
    turn = np.abs((np.roll(heading, -1) - heading + np.pi) % (2 * np.pi) - np.pi)
    perimeter = np.hypot(edges[:, 0], edges[:, 1]).sum()
    return Polygon(pts).area + perimeter * w + w * w * np.tan(turn / 2).sum()


# the convex hull of campaign seed 1's orchard 2 (its lanes and rows), bit for bit as GEOS
# gave it: its second and third vertices are 3e-17 m apart
HULL_WITH_A_REPEAT = [
    (float.fromhex(x), float.fromhex(y))
    for x, y in [
        ("0x1.895ad8d35434fp+2", "-0x1.9ed03ceafd75ep-1"),
        ("-0x1.4ff76c31a9080p-8", "0x1.35fa8201c3520p-5"),
        ("-0x1.4ff76c31a9092p-8", "0x1.35fa8201c3524p-5"),
        ("0x1.ac69d764fdabbp-2", "0x1.b8b335d06a634p+1"),
        ("0x1.94c314b1a8ccap-1", "0x1.8cf43d60056dep+2"),
        ("0x1.b9af37cf70972p+2", "0x1.5f02ee06dc380p+2"),
        ("0x1.a5c279f03e883p+2", "0x1.61128d7200372p+1"),
    ]
]


def test_a_repeated_vertex_keeps_its_mitred_corner_and_warns_nothing():
    repeated = Polygon(HULL_WITH_A_REPEAT)
    clean = np.array([*HULL_WITH_A_REPEAT[:2], *HULL_WITH_A_REPEAT[3:], HULL_WITH_A_REPEAT[0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # GEOS's 0/0 on the repeat warned here
        grown = mitre_offset(repeated, 4.0)
    # the repeat made GEOS bevel that corner: 197.7 m2 instead of 202.4
    assert grown.area == pytest.approx(_mitred_area(clean, 4.0), rel=1e-9)
    assert grown.area == pytest.approx(202.414, abs=0.01)

"""The touch-up round an obstacle's shadow (mower_ctl/mission/touchup.py): its geometry, when
a pass gets one, and the navigator that drives it and resumes it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_base.messages import Pose2D
from mower_ctl.config import Config
from mower_ctl.frame import ScanOutcome, Seen
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.drive import BlockNavigator
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission
from mower_ctl.mission.touchup import (
    MAX_SLOPE_RAD,
    Shadow,
    bulb_excursion_m,
    clearance_m,
    close_valleys,
    known,
    line_round,
    min_obstacle_gap_m,
    shadows,
    touch_up,
)
from mower_ctl.mission.turns import NoTurn

CFG = Config()
R = 0.8
STOP_HALF = CFG.safety.stop_zone.half_width_m


@pytest.mark.parametrize("height", [0.3, 0.65, 1.2, 2.0])
def test_a_bulb_rises_to_its_height_and_back_with_no_curvature_above_the_turns(height):
    u = np.arange(0.0, 6.0, 0.005)
    y = bulb_excursion_m(u, height, R)
    assert y[0] == pytest.approx(height)
    assert y[-1] == 0.0 and np.all(y >= 0.0) and np.all(np.diff(y) <= 1e-12)
    slope = np.diff(y) / np.diff(u)
    assert np.abs(slope).max() <= math.tan(MAX_SLOPE_RAD) + 1e-6
    assert np.abs(np.diff(y)).max() < 0.01  # continuous
    d1 = np.gradient(y, u)
    k = np.abs(np.gradient(d1, u)) / (1.0 + d1**2) ** 1.5
    assert k[5:-5].max() <= 1.0 / R * 1.05  # two arcs of the turning radius and a straight
    assert bulb_excursion_m(u, 0.0, R).max() == 0.0 and bulb_excursion_m(u, -1.0, R).max() == 0.0


@pytest.mark.parametrize("d", [-0.5, 0.0, 0.4])
@pytest.mark.parametrize("side", [1, -1])
def test_the_line_round_obstacles_keeps_the_clearance_and_returns_to_the_line(d, side):
    obstacles = [Shadow(6.0, d, 0.12), Shadow(7.0, -0.2, 0.1)]
    sd = line_round(14.0, obstacles, side, R, STOP_HALF)
    for o in obstacles:
        gap = np.hypot(sd[:, 0] - o.s_m, sd[:, 1] - o.d_m).min()
        assert gap >= clearance_m(o.radius_m, STOP_HALF) - 0.01
    assert np.all(side * sd[:, 1] >= 0.0)  # on its side only
    far = (sd[:, 0] < 2.5) | (sd[:, 0] > 10.5)
    assert np.abs(sd[far, 1]).max() < 1e-9  # the line itself away from them
    assert sd[0, 0] == 0.0 and sd[-1, 0] == pytest.approx(14.0)


def _turn_per_m(sd: np.ndarray) -> np.ndarray:
    """The polyline's heading change per metre at each inner vertex (its curvature)."""
    d = np.diff(sd, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    step = np.hypot(d[:, 0], d[:, 1])
    return np.abs(np.diff(heading)) / ((step[1:] + step[:-1]) / 2.0)


@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("gap_m", [1.0, 1.45, 2.0])
def test_where_two_bulbs_meet_the_line_turns_no_tighter_than_the_turning_radius(side, gap_m):
    """Campaign seed 1, orchard 111: a box and, 1.45 m on, a 0.35 m cylinder (remembered
    radii 0.24 and 0.13 m). The larger of the first bulb going down and the next coming up
    was a corner of 95 degrees in one 0.1 m step, 0.8 m before the cylinder and pointing at
    it; the robot went on into the cylinder. The valley is now an arc of the turning radius,
    and every obstacle keeps its clearance."""
    obstacles = [Shadow(6.0, 0.16 * side, 0.24), Shadow(6.0 + gap_m, 0.29 * side, 0.13)]
    sd = line_round(14.0, obstacles, side, R, STOP_HALF)
    assert _turn_per_m(sd).max() <= 1.0 / R * 1.01
    for o in obstacles:
        gap = np.hypot(sd[:, 0] - o.s_m, sd[:, 1] - o.d_m).min()
        assert gap >= clearance_m(o.radius_m, STOP_HALF) - 0.01
    assert np.all(side * sd[:, 1] >= 0.0)
    assert abs(sd[0, 1]) < 1e-9 and abs(sd[-1, 1]) < 1e-9


def test_two_bulbs_that_cross_on_their_way_down_meet_in_an_arc_too():
    """A wide obstacle (its top arc as wide as its clearance) and a narrow one farther out
    and 0.6 m on: the taller narrow bulb crosses the wide one on its way down, not only
    between their tops."""
    obstacles = [Shadow(7.0, 0.0, 0.9), Shadow(7.6, 1.2, 0.1)]
    sd = line_round(14.0, obstacles, 1, R, STOP_HALF)
    assert _turn_per_m(sd).max() <= 1.0 / R * 1.01
    for o in obstacles:
        gap = np.hypot(sd[:, 0] - o.s_m, sd[:, 1] - o.d_m).min()
        assert gap >= clearance_m(o.radius_m, STOP_HALF) - 0.01


@pytest.mark.parametrize("radius", [0.1, 0.3, 0.45])
@pytest.mark.parametrize("between", [0.0, 0.05])
def test_filling_the_valleys_leaves_a_bulb_alone_as_it_was_but_at_its_feet(radius, between):
    s = np.arange(0.0, 20.0 + 1e-9, 0.1)
    c = clearance_m(radius, STOP_HALF)
    y = bulb_excursion_m(s - 10.0 - between, c + 0.2, R, max(R, c))
    closed = close_valleys(y, 0.1, R)
    assert np.all(closed >= y)
    assert (closed - y).max() <= 0.05  # the sampled closing (docstring: 4.7 cm measured)
    top = np.abs(s - 10.0) <= 0.5
    assert np.abs(closed[top] - y[top]).max() < 1e-9
    assert np.array_equal(close_valleys(np.zeros(50), 0.1, R), np.zeros(50))
    # a bulb whose foot reaches a pass's end keeps the end where it was (on the line)
    edge = bulb_excursion_m(s - 1.5, c, R, max(R, c))
    assert close_valleys(edge, 0.1, R)[0] == edge[0]
    # the line round a lone obstacle, or two that do not meet, is the bulbs as drawn
    for obstacles in ([Shadow(10.0 + between, 0.2, radius)],
                      [Shadow(4.0, 0.2, radius), Shadow(16.0, -0.1, radius)]):  # fmt: skip
        sd = line_round(20.0, obstacles, 1, R, STOP_HALF)
        drawn = np.zeros(len(sd))
        for o in obstacles:
            co = clearance_m(o.radius_m, STOP_HALF)
            drawn = np.maximum(drawn, bulb_excursion_m(sd[:, 0] - o.s_m, co + o.d_m, R, max(R, co)))
        assert np.array_equal(sd[:, 1], drawn)


def block_plan():
    m = map_from_geojson(block_geojson(BlockSpec(lanes=2, lane_width_m=3.2)), "b")
    return plan_mission(m, CFG.mission, CFG.drives.track_width_m)


def pass_of(pick):
    """The block, its pass that ``pick`` (max or min) finds by its corridor's width (the
    middle of a lane, or by the trunks), the planned turn after it and the turning space."""
    plan = block_plan()
    i = pick(range(len(plan.passes) - 1), key=lambda k: plan.passes[k].drive_width_m)
    return plan, plan.passes[i], plan.turns[i], plan.space


def test_only_an_obstacle_the_pass_swerved_round_by_more_than_the_overlap_and_band_counts():
    p = block_plan().passes[0]
    m = CFG.mission
    infl = CFG.control.obstacle_inflation_m
    s = np.linspace(0.0, p.length_m, 200)
    swerve = m.overlap_m + m.touch_up_min_band_m
    on_line = np.array([[5.0, 0.05]])
    r, no = np.array([0.1]), np.array([False])

    def driven(peak):
        return np.column_stack([s, peak * np.exp(-(((s - 5.0) / 1.5) ** 2))])

    assert shadows(p, on_line, r, no, driven(swerve + 0.05), m, infl) == [Shadow(5.0, 0.05, 0.1)]
    assert shadows(p, on_line, r, no, driven(swerve - 0.05), m, infl) == []
    assert shadows(p, on_line, r, np.array([True]), driven(0.8), m, infl) == []  # a person
    beside = np.array([[5.0, m.cut_width_m / 2 + 0.1 + infl + 0.01]])  # its disc not in the band
    assert shadows(p, beside, r, no, driven(0.8), m, infl) == []
    beyond = np.array([[p.length_m + 0.5, 0.0]])  # not along the pass
    assert shadows(p, beyond, r, no, driven(0.8), m, infl) == []
    # a swerve elsewhere along the pass is not this obstacle's
    far = np.column_stack([s, 0.8 * np.exp(-(((s - 12.0) / 0.5) ** 2))])
    assert shadows(p, on_line, r, no, far, m, infl) == []


def test_a_touch_up_goes_round_the_obstacle_both_ways_and_ends_in_the_planned_turn():
    plan, p, then, space = pass_of(max)  # the middle of its lane: room on both sides
    found = [Shadow(p.length_m / 2.0, 0.0, 0.1)]
    leg = touch_up(p, then, found, [], space, plan.radius_m, False, STOP_HALF)
    assert leg.type == "touch-up" and space.fits(leg.poses)
    assert np.allclose(leg.poses[0, :2], p.end_pose()[:2])
    assert np.allclose(leg.poses[-1, :2], then.poses[-1, :2])  # the next pass's start
    gap = min_obstacle_gap_m(leg, p, found)
    assert gap >= STOP_HALF + 0.1  # the stop zone's band and the margin, from its edge
    # both sides of it: the path passes left and right of the obstacle
    sd = p.drive_frame.to_row_array(leg.poses[:, :2])
    at = np.abs(sd[:, 0] - found[0].s_m) < 0.05
    assert sd[at, 1].max() > 0.5 and sd[at, 1].min() < -0.5
    # two drives of the lane, two turns and the planned one
    assert leg.length_m > 2 * p.length_m + then.length_m
    assert leg.inner_wheel_min_mps(CFG.mission.turn_speed_mps, CFG.drives.track_width_m) >= 0


def test_beside_a_trunk_line_both_drives_go_round_on_the_side_with_room():
    plan, p, then, space = pass_of(min)  # an outer pass of its lane, by the trunks
    found = [Shadow(p.length_m / 2.0, 0.0, 0.1)]
    leg = touch_up(p, then, found, [], space, plan.radius_m, False, STOP_HALF)
    assert space.fits(leg.poses)
    sd = p.drive_frame.to_row_array(leg.poses[:, :2])
    at = np.abs(sd[:, 0] - found[0].s_m) < 0.05
    side = np.sign(sd[at, 1])
    assert len(set(side)) == 1  # one side, twice
    trees = p.drive_frame.to_row_array(
        np.vstack([p.lane.left.trees_enu_m, p.lane.right.trees_enu_m])
    )
    nearest = trees[np.argmin(np.abs(trees[:, 1]))]
    assert side[0] == -np.sign(nearest[1])  # away from the nearer trunk line


def seen_with(obstacles_sd, radii, persons):
    return Seen(
        scan_stamp_s=None,
        outcome=ScanOutcome.NONE,
        blind_reason="",
        lidar_last_s=None,
        lidar_blind_last_s=None,
        zone_points=None,
        obstacles_now=0,
        obstacles_sd=np.asarray(obstacles_sd, float),
        radii_m=np.asarray(radii, float),
        persons=np.asarray(persons, bool),
        intrusion=False,
    )


def step(nav, pose, seen, decision, dt, now):
    """One tick as the loop runs it: the replan task's work (a touch-up's new leg), then the
    control task's track (as the next tick's, in the loop: the replan task runs after it)."""
    replanned = nav.replan(pose, seen, now)
    nav.track(pose, seen, decision, dt, now)
    return replanned


def swerved_first_pass():
    """A navigator at the end of the block's first pass, which swerved 0.6 m round the
    middle of its line: the plan, the navigator, the pass and the middle's s."""
    plan = block_plan()
    nav = BlockNavigator(CFG, plan)
    p = plan.passes[0]
    mid = p.length_m / 2.0
    s = np.linspace(0.0, p.length_m, 300)
    nav._driven_sd = list(zip(s, 0.6 * np.exp(-(((s - mid) / 1.5) ** 2)), strict=True))
    return plan, nav, p, mid


def test_the_navigator_drives_a_touch_up_after_a_swerve_and_resumes_it_where_it_was():
    plan, nav, p, mid = swerved_first_pass()
    seen = seen_with([[mid, 0.0]], [0.1], [False])
    nav._pass_ended(seen, 10.0)
    assert nav.turning and nav._touch_up == ([Shadow(mid, 0.0, 0.1)], [])
    assert len(nav.touch_ups_m) == 1 and nav.touch_ups_m[0] > 2 * p.length_m
    # on the way back along the pass (T1), in the lane's middle, heading back
    x, y = p.drive_frame.to_enu(mid + 2.0, 0.0)
    yaw = p.end_pose()[2] + math.pi
    pose = Pose2D(20.0, x, y, yaw)
    rec = nav.snapshot(pose)
    assert rec["leg"] == "turn" and len(rec["touch_up"]) == 1
    again = BlockNavigator(CFG, plan, resume=rec)
    assert again._touch_up is not None and len(again._touch_up[0]) == 1
    assert np.allclose(again._turn_sd, nav._turn_sd, atol=1e-3)  # the same leg
    from mower_ctl.safety import Decision, State

    again.track(pose, None, Decision(State.PAUSED, 0.0, (), False), 0.02, 20.0)
    # resumed on T1, heading back: not on T2, the same place the other way
    path = again._turn_sd
    i = again._turn_i
    step = path[min(i + 1, len(path) - 1)] - path[i]
    heading = math.atan2(step[1], step[0])
    rp_heading = again.rows.yaw_to_row(yaw)
    assert abs(math.remainder(heading - rp_heading, 2 * math.pi)) < math.pi / 2
    assert i < len(path) / 2  # T1 comes before T2
    # the same place heading forward, as on T2: the later stretch of the two
    x, y = p.drive_frame.to_enu(mid - 2.0, 0.0)
    fwd_pose = Pose2D(30.0, x, y, p.end_pose()[2])
    rec = nav.snapshot(fwd_pose)
    later = BlockNavigator(CFG, plan, resume=rec)
    later.track(fwd_pose, None, Decision(State.PAUSED, 0.0, (), False), 0.02, 30.0)
    rp = (later.rows.to_row(x, y), later.rows.yaw_to_row(fwd_pose.yaw_rad))
    path = later._turn_sd
    here = np.flatnonzero(np.hypot(path[:, 0] - rp[0][0], path[:, 1] - rp[0][1]) < 0.06)
    assert len(here) >= 2 and here.min() < len(path) / 2  # T1 and T2 both pass here
    assert later._turn_i >= here.max() - 1  # T2's


def test_a_touch_up_is_planned_again_round_where_its_obstacle_is_remembered_now():
    """Under RTK float the remembered obstacle moves with the pose it is seen from (0.2 m
    across the line on the missions' canopy block): the leg planned round where it was would
    take its disc into the stop zone. 3 cm is noise; 12 cm gets a new leg round the new place,
    followed on from where the robot is, its clearance kept, the turn's start time kept."""
    from mower_ctl.mission.drive import TOUCH_UP_REPLAN_M, TOUCH_UP_STAY_M
    from mower_ctl.safety import Decision, State

    plan, nav, p, mid = swerved_first_pass()
    nav._pass_ended(seen_with([[mid, 0.0]], [0.1], [False]), 10.0)
    assert nav._touch_up == ([Shadow(mid, 0.0, 0.1)], [])
    old = nav._turn_sd.copy()
    # on T1, heading back along the pass, the obstacle 4 m ahead: seen whole (its near face
    # beyond the lowest beam's reach over a return off the ground, and the margin)
    x, y = p.drive_frame.to_enu(mid + 4.0, 0.0)
    pose = Pose2D(20.0, x, y, p.end_pose()[2] + math.pi)
    paused = Decision(State.PAUSED, 0.0, (), False)

    def remembered_at(d_m, *more):
        xy = [p.drive_frame.to_enu(mid, d_m), *(p.drive_frame.to_enu(*m) for m in more)]
        n = len(xy)
        return seen_with([nav.rows.to_row(*e) for e in xy], [0.1] * n, [False] * n)

    def gap(path_sd, d_m):
        ox, oy = nav.rows.to_row(*p.drive_frame.to_enu(mid, d_m))
        return np.hypot(path_sd[:, 0] - ox, path_sd[:, 1] - oy).min()

    want = clearance_m(0.1, STOP_HALF) - 0.011
    side = 1.0 if gap(old, 0.12) < gap(old, -0.12) else -1.0  # towards the nearer bulb
    # the tick the touch-up began: its sight was made in the ended pass's frame, not the
    # navigator's now; no new leg from it however far the obstacle seems to have moved
    assert not nav.replan(pose, remembered_at(side * 0.3), 10.0)
    assert nav.touch_up_replans == 0 and np.array_equal(nav._turn_sd, old)
    assert not step(nav, pose, remembered_at(side * 0.03), paused, 0.02, 20.0)
    assert 0.03 < TOUCH_UP_REPLAN_M and nav.touch_up_replans == 0
    assert np.array_equal(nav._turn_sd, old)
    # 2 m ahead a short obstacle is seen in part (by the lowest ring) or not at all: its
    # remembered place wanders with those views, so it moves no leg there
    xn, yn = p.drive_frame.to_enu(mid + 2.0, 0.0)
    near = Pose2D(20.0, xn, yn, pose.yaw_rad)
    assert not nav.replan(near, remembered_at(side * 0.12), 20.01)
    assert nav.touch_up_replans == 0 and np.array_equal(nav._turn_sd, old)
    assert nav.replan(pose, remembered_at(side * 0.12), 20.02)  # the replan task's work
    rec = nav.snapshot(pose)  # before a track finds its place on the new leg: the record
    assert nav._turn_i < 0 and rec["turn_fraction"] == round(nav._resume_fraction, 3)
    nav.track(pose, remembered_at(side * 0.12), paused, 0.02, 20.02)
    assert nav.touch_up_replans == 1 and nav.touch_ups_unfit == 0
    (moved,), others = nav._touch_up
    assert (moved.s_m, moved.d_m) == pytest.approx((mid, side * 0.12), abs=1e-9)
    assert others == []
    # the old leg was too near the new place, the new one is not
    assert gap(old, side * 0.12) < want <= gap(nav._turn_sd, side * 0.12)
    assert nav.leg.started_s == 10.0 and nav.turning
    here = nav._turn_sd[nav._turn_i]
    assert math.dist(here, nav.rows.to_row(x, y)) < TOUCH_UP_STAY_M  # on from the robot's
    assert nav._turn_i < len(nav._turn_sd) / 2  # place, on T1
    step(nav, pose, remembered_at(side * 0.12), paused, 0.02, 20.04)
    assert nav.touch_up_replans == 1  # planned round the new place: nothing moved since
    # moved on, with another obstacle remembered 0.75 m beyond it: a leg round both
    step(nav, pose, remembered_at(side * 0.2, (mid, side * 0.95)), paused, 0.02, 20.06)
    assert nav.touch_up_replans == 2 and len(nav._touch_up[1]) == 1
    sd = nav._turn_sd
    assert gap(sd, side * 0.2) >= want and gap(sd, side * 0.95) >= want


def test_a_touch_up_that_no_longer_fits_goes_on_as_planned_and_is_not_tried_each_tick(
    monkeypatch,
):
    """Moved, with another obstacle 0.75 m on its left and a person in the lane on its
    right (grown by the person clearance): no new leg fits. The old one goes on (the stop
    zone still stops the robot where it must), no shadow is counted as left, and the
    planning is not done again each tick while nothing moves further."""
    import mower_ctl.mission.drive as drive
    from mower_ctl.safety import Decision, State

    plan, nav, p, mid = swerved_first_pass()
    nav._pass_ended(seen_with([[mid, 0.0]], [0.1], [False]), 10.0)
    old = nav._turn_sd.copy()
    calls = []
    real = drive.touch_up
    monkeypatch.setattr(drive, "touch_up", lambda *a: calls.append(1) or real(*a))
    x, y = p.drive_frame.to_enu(mid + 4.0, 0.0)
    pose = Pose2D(20.0, x, y, p.end_pose()[2] + math.pi)
    xy = [p.drive_frame.to_enu(*sd) for sd in ((mid, 0.12), (mid, 0.87), (mid + 3.0, -0.6))]
    seen = seen_with([nav.rows.to_row(*e) for e in xy], [0.1, 0.1, 0.25], [False, False, True])
    for k in range(3):
        step(nav, pose, seen, Decision(State.PAUSED, 0.0, (), False), 0.02, 20.0 + 0.02 * k)
    assert len(calls) == 1 and nav.touch_up_replans == 0 and nav.touch_ups_unfit == 0
    assert np.array_equal(nav._turn_sd, old) and nav._touch_up[0] == [Shadow(mid, 0.0, 0.1)]


def test_a_pass_that_kept_its_line_gets_no_touch_up():
    plan = block_plan()
    nav = BlockNavigator(CFG, plan)
    p = plan.passes[0]
    s = np.linspace(0.0, p.length_m, 300)
    nav._driven_sd = list(zip(s, np.full(len(s), 0.03), strict=True))
    nav._pass_ended(seen_with([[p.length_m / 2.0, 0.6]], [0.1], [False]), 10.0)
    assert nav.turning and nav._touch_up is None and nav.touch_ups_m == []
    assert "touch_up" not in nav.snapshot(Pose2D(11.0, *p.end_pose()))


def test_the_touch_up_keeps_its_clearance_from_everything_else_remembered():
    """Another obstacle 0.75 m beside the one it goes round: the left bulb would pass 5 cm
    from it. Round both on the left there is no room in the lane, so both drives go right,
    clear of both. A person in the lane (grown by the 1 m person clearance) leaves no room:
    no touch-up."""
    plan, p, then, space = pass_of(max)
    found = [Shadow(p.length_m / 2.0, 0.0, 0.1)]
    other = Shadow(p.length_m / 2.0, 0.75, 0.1)
    alone = line_round(p.length_m, found, 1, R, STOP_HALF)
    assert np.hypot(alone[:, 0] - other.s_m, alone[:, 1] - other.d_m).min() < 0.2
    leg = touch_up(p, then, found, [other], space, R, False, STOP_HALF)
    for o in (*found, other):
        gap = min_obstacle_gap_m(leg, p, [o])
        assert gap >= clearance_m(o.radius_m, STOP_HALF) - o.radius_m - 0.011
    sd = p.drive_frame.to_row_array(leg.poses[:, :2])
    at = np.abs(sd[:, 0] - found[0].s_m) < 0.05
    assert sd[at, 1].max() < 0.0  # right of both, twice
    person = known(np.array([[p.length_m / 2.0 + 3.0, -0.6]]), np.array([0.25]),
                   np.array([True]), CFG.safety.person_clearance_m)  # fmt: skip
    assert person[0].radius_m == pytest.approx(0.25 + CFG.safety.person_clearance_m)
    with pytest.raises(NoTurn):
        touch_up(p, then, found, [other, *person], space, R, False, STOP_HALF)


@pytest.mark.parametrize("radius", [0.3, 0.6, 1.0])
def test_round_a_wide_obstacle_the_clearance_holds_all_round(radius):
    """The top arc is as wide as the clearance where that is wider than the turning radius:
    the obstacle stays out of the stop zone's band all the way round."""
    sd = line_round(20.0, [Shadow(10.0, 0.0, radius)], 1, R, STOP_HALF)
    gap = np.hypot(sd[:, 0] - 10.0, sd[:, 1]).min() - radius
    assert gap >= STOP_HALF + 0.15 - 0.01


def test_a_new_leg_is_not_taken_where_the_robot_is_not_on_it_nor_round_a_person(monkeypatch):
    """A new leg whose nearest place is more than TOUCH_UP_STAY_M from the robot (round the
    other side of the obstacle, 1.4 m or more across it) is not taken: the old leg goes on.
    One 0.3 m off (a bulb's ramp moved) is. And the nearest thing remembered being perhaps
    a person, it is never taken for the obstacle."""
    import dataclasses

    import mower_ctl.mission.drive as drive
    from mower_ctl.safety import Decision, State

    paused = Decision(State.PAUSED, 0.0, (), False)
    real = drive.touch_up
    for shift_m, taken in ((1.2, False), (0.3, True)):
        plan, nav, p, mid = swerved_first_pass()
        nav._pass_ended(seen_with([[mid, 0.0]], [0.1], [False]), 10.0)
        old = nav._turn_sd.copy()
        yaw = p.end_pose()[2]
        normal = np.array([-math.sin(yaw), math.cos(yaw)])

        def beside(*a, shift_m=shift_m, normal=normal):
            leg = real(*a)
            poses = leg.poses.copy()
            poses[:, :2] += shift_m * normal
            return dataclasses.replace(leg, poses=poses)

        monkeypatch.setattr(drive, "touch_up", beside)
        x, y = p.drive_frame.to_enu(mid + 4.5, 0.0)  # on T1's line, heading back
        pose = Pose2D(20.0, x, y, yaw + math.pi)
        moved = nav.rows.to_row(*p.drive_frame.to_enu(mid, 0.12))
        step(nav, pose, seen_with([moved], [0.1], [False]), paused, 0.02, 20.0)
        assert nav.touch_up_replans == int(taken)
        assert np.array_equal(nav._turn_sd, old) is not taken
        assert (nav._touch_up[0] == [Shadow(mid, 0.0, 0.1)]) is not taken
        monkeypatch.setattr(drive, "touch_up", real)
    # a person remembered where the obstacle was, 12 cm off: not the obstacle
    plan, nav, p, mid = swerved_first_pass()
    nav._pass_ended(seen_with([[mid, 0.0]], [0.1], [False]), 10.0)
    old = nav._turn_sd.copy()
    x, y = p.drive_frame.to_enu(mid + 4.5, 0.0)
    pose = Pose2D(20.0, x, y, p.end_pose()[2] + math.pi)
    person = nav.rows.to_row(*p.drive_frame.to_enu(mid, 0.12))
    step(nav, pose, seen_with([person], [0.25], [True]), paused, 0.02, 20.0)
    assert nav.touch_up_replans == 0 and np.array_equal(nav._turn_sd, old)


def test_during_a_touch_up_perception_fits_the_lane_it_mows_again_the_other_way():
    """A touch-up after a pass whose next pass lies in another lane (passes skip lanes):
    the robot drives back along its lane, so perception fits that lane's rows, the other
    way (it fitted the next pass's lane, and under the canopy no fit held the robot: the
    canopy block's touch-up drove 29 m below RTK fixed and unheld, its blade off). From
    the hand-over, the next pass's lane."""
    from mower_ctl.navigate import row_pose

    plan = block_plan()
    i = next(k for k in range(len(plan.passes) - 1)
             if plan.passes[k].lane.id != plan.passes[k + 1].lane.id)  # fmt: skip
    p, q = plan.passes[i], plan.passes[i + 1]
    mid = p.length_m / 2.0
    s = np.linspace(0.0, p.length_m, 300)
    swerve = list(zip(s, 0.6 * np.exp(-(((s - mid) / 1.5) ** 2)), strict=True))

    def at_pass_end(seen):
        nav = BlockNavigator(CFG, plan)
        nav._start(i)
        nav._driven_sd = list(swerve)
        assert nav.lane_geometry[1] == pytest.approx(p.frame.bearing_deg)  # its own lane
        frame = nav.rows
        nav._pass_ended(seen, 10.0)
        assert nav.turning and nav.rows is not frame  # the controller moves its stages now
        return nav

    def trees(lane):
        return np.vstack((lane.left.trees_enu_m, lane.right.trees_enu_m))

    nav = at_pass_end(seen_with([[mid, 0.0]], [0.1], [False]))
    assert nav._touch_up is not None
    (x0, y0), bearing, width, trunks, _ = nav.lane_geometry
    assert bearing == pytest.approx((p.frame.bearing_deg + 180.0) % 360.0)
    assert abs(p.lane.frame.to_row(x0, y0)[1]) < 1e-9  # on its centre line
    assert width == p.lane.width_m and np.array_equal(trunks, trees(p.lane))
    assert not np.array_equal(trunks, trees(q.lane))
    # the planned turn alone (nothing to mow again): the next pass's lane at once
    plain = at_pass_end(None)
    assert plain._touch_up is None
    assert plain.lane_geometry[1] == pytest.approx(q.frame.bearing_deg)
    assert np.array_equal(plain.lane_geometry[3], trees(q.lane))
    # the touch-up handed over: the next pass's lane, in a frame of its own
    frame = nav.rows
    x, y, yaw = q.start_pose()
    nav._hand_over(row_pose(nav.rows, Pose2D(30.0, x, y, yaw)), 30.0)
    assert not nav.turning and nav.rows is not frame
    assert nav.lane_geometry[1] == pytest.approx(q.frame.bearing_deg)
    assert np.array_equal(nav.lane_geometry[3], trees(q.lane))

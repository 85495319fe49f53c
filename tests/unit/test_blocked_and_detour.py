"""The planner's paths against the supervisor's stop band, a blocked way, and the detour of a
block's pass round an obstacle in its lane (docs/planner.md, docs/missions.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mower_base.messages import Pose2D
from mower_ctl.config import Config
from mower_ctl.config.checks import MIN_BAND_MARGIN_M, control_problems
from mower_ctl.control import ReferencePlanner, RowPose
from mower_ctl.frame import ScanOutcome, Seen
from mower_ctl.geo import RowFrame
from mower_ctl.navigate import DetourLane, Navigator, Pass
from mower_ctl.planning.navgrid import NavigationFunction, NavParams
from mower_ctl.safety import Decision, State

CFG = Config()
PARAMS = CFG.planner[CFG.control.planner_set]
BAND_M = CFG.safety.stop_zone.half_width_m


def edge_distance_m(path: np.ndarray, obstacles: np.ndarray, radii: np.ndarray) -> float:
    """The closest any path point comes to an obstacle's edge."""
    d = np.hypot(path[:, None, 0] - obstacles[None, :, 0], path[:, None, 1] - obstacles[None, :, 1])
    return float((d - radii[None, :]).min())


def test_a_way_the_planner_finds_passes_every_obstacle_outside_the_stop_band():
    """Random lanes of one or two obstacles: where the planner does not report the way
    blocked, its rollout keeps out of the band the supervisor stops for, with the margin;
    where it does, it is the rollout that squeezed into the band (the old stall)."""
    rng = np.random.default_rng(20261223)
    found = blocked_close = 0
    for _ in range(120):
        width = rng.uniform(2.0, 4.0)
        n = int(rng.integers(1, 3))
        obs = np.column_stack([rng.uniform(2.5, 5.0, n), rng.uniform(-width / 2, width / 2, n)])
        radii = rng.uniform(0.05, 0.3, n)
        rp = ReferencePlanner(CFG.control, PARAMS, width)
        rp.update((10.0, 0.0), obs, radii, 0.0, 0.0)
        path = rp.reference(RowPose(0.0, 0.0, 0.0))
        edge = edge_distance_m(path, obs, radii)
        if rp.blocked:
            blocked_close += edge < BAND_M
        else:
            found += 1
            assert edge >= BAND_M + MIN_BAND_MARGIN_M, (width, obs.tolist(), radii.tolist())
    assert found >= 60  # most layouts have a way
    assert blocked_close >= 1  # and the blocked ones are the squeezes the supervisor stops for


def test_a_clear_lane_is_not_blocked_and_a_lane_an_obstacle_fills_is():
    rp = ReferencePlanner(CFG.control, PARAMS, 2.0)  # a corridor of 1.3 m for the centre
    rp.update((10.0, 0.0), np.zeros((0, 2)), np.zeros(0), 0.0, 0.0)
    rp.reference(RowPose(0.0, 0.0, 0.0))
    assert not rp.blocked
    rp.update((10.0, 0.0), np.array([[3.0, 0.1]]), np.array([0.1]), 0.0, 0.0)
    path = rp.reference(RowPose(0.0, 0.0, 0.0))
    assert rp.blocked
    assert edge_distance_m(path, np.array([[3.0, 0.1]]), np.array([0.1])) < BAND_M


def test_a_planner_about_an_offset_centre_is_the_same_planner_moved():
    obs, radii, goal = np.array([[3.0, 0.4], [6.0, -0.5]]), np.array([0.15, 0.2]), (10.0, 0.2)
    here = ReferencePlanner(CFG.control, PARAMS, 3.0)
    here.update(goal, obs, radii, 0.0, 0.0)
    c = 0.8
    moved = ReferencePlanner(CFG.control, PARAMS, 3.0, centre_d_m=c)
    moved.update((goal[0], goal[1] + c), obs + [0.0, c], radii, 0.0, 0.0)
    a = here.reference(RowPose(0.0, 0.1, 0.05))
    b = moved.reference(RowPose(0.0, 0.1 + c, 0.05))
    np.testing.assert_allclose(b, a + [0.0, c], atol=1e-9)
    assert here.blocked == moved.blocked is False


def test_cut_off_names_free_cells_with_no_way_to_the_goal():
    p = NavParams(0.2, 0.4, 0.2, 0.5, 0.05, 0.4)
    wall = np.array([[3.0, d] for d in np.arange(-1.0, 1.01, 0.1)])
    nav = NavigationFunction(np.array([8.0, 0.0]), wall, np.full(len(wall), 0.1), 2.0, (0, 9), p)
    assert nav.cut_off(np.array([[1.0, 0.0], [1.5, 0.0]]))  # behind the wall
    assert not nav.cut_off(np.array([[5.0, 0.0], [6.0, 0.0]]))  # past it
    # the cut-off space ends at the wall (s = 3 less its clearance): near from s = 1, not
    # within a metre of s = 0
    assert nav.cut_off(np.array([[1.0, 0.0], [1.5, 0.0]]), within_m=2.0)
    assert not nav.cut_off(np.array([[0.0, 0.0], [0.5, 0.0]]), within_m=1.0)


def test_a_wall_far_ahead_is_not_a_blocked_way_until_the_robot_nears_it():
    wall = np.array([[20.0, d] for d in np.arange(-1.0, 1.01, 0.1)])
    rp = ReferencePlanner(CFG.control, PARAMS, 2.0)
    rp.update((30.0, 0.0), wall, np.full(len(wall), 0.1), 0.0, 0.0)
    rp.reference(RowPose(0.0, 0.0, 0.0))
    assert not rp.blocked  # 20 m ahead: nothing to go round yet
    rp.update((30.0, 0.0), wall, np.full(len(wall), 0.1), 17.0, 1.0)
    rp.reference(RowPose(17.0, 0.0, 0.0))
    assert rp.blocked


def test_the_configuration_refuses_an_inflation_inside_the_stop_band():
    c = dataclasses.replace(CFG.control, method="improved")  # no grid clearance beyond
    cfg = dataclasses.replace(CFG, control=c)
    problems = control_problems(cfg, 3.0, "mission.row_width_m")
    assert any(
        p.startswith("control.obstacle_inflation_m:") and "safety.stop_zone.half_width_m" in p
        for p in problems
    ), problems
    ok = dataclasses.replace(cfg, control=dataclasses.replace(c, obstacle_inflation_m=0.48))
    assert not any("obstacle_inflation_m" in p for p in control_problems(ok, 3.0, "x"))
    assert not any("obstacle_inflation_m" in p for p in control_problems(CFG, 3.0, "x"))
    wide = dataclasses.replace(CFG.control, half_width_m=0.45)  # a wider robot, same inflation
    problems = control_problems(dataclasses.replace(CFG, control=wide), 3.0, "x")
    assert any(p.startswith("control.obstacle_inflation_m: must be at least") for p in problems)


def seen_with(obstacles: np.ndarray, radii: np.ndarray) -> Seen:
    n = len(obstacles)
    return Seen(
        0.0, ScanOutcome.PERCEIVED, "", 0.0, None, (0, 0), n, obstacles, radii,
        np.zeros(n, dtype=bool), False,
    )  # fmt: skip


RUNNING = Decision(State.RUNNING, 1.0, (), True)


def drive(nav: Navigator, seen: Seen, seconds: float) -> list[tuple[float, float]]:
    """Integrate the wanted wheel speeds (unicycle) from the pass's start; the track."""
    x = y = yaw = 0.0
    b, dt, track = CFG.drives.track_width_m, 0.02, []
    for k in range(int(seconds / dt)):
        now = k * dt
        pose = Pose2D(now, x, y, yaw)
        nav.replan(pose, seen, now)
        left, right = nav.track(pose, seen, RUNNING, dt, now).wanted_mps
        v, w = (left + right) / 2.0, (right - left) / b
        x, y, yaw = x + v * np.cos(yaw) * dt, y + v * np.sin(yaw) * dt, yaw + w * dt
        track.append((x, y))
        if nav.mission_done:
            break
    return track


def test_a_pass_blocked_in_its_corridor_goes_round_in_the_lane_and_ends():
    """An outer pass 1.0 m from its trunk line (a corridor of 2.0 m) with an obstacle just
    off its line: no way past in the corridor, a way in the lane's wider half."""
    frame = RowFrame((0.0, 0.0), 90.0)  # +s east: the row frame is the ENU frame here
    obs, radii = np.array([[4.0, -0.1]]), np.array([0.15])
    seen = seen_with(obs, radii)
    lane = DetourLane(width_m=3.2, centre_d_m=0.6)
    nav = Navigator(CFG, frame, 2.0, (Pass((0.0, 0.0), (9.0, 0.0)),), detour=lane)
    track = np.array(drive(nav, seen, 40.0))
    assert nav.mission_done and nav.detours == 1
    assert edge_distance_m(track, obs, radii) >= BAND_M + MIN_BAND_MARGIN_M
    room = lane.width_m / 2 - CFG.control.half_width_m  # the robot's centre inside the lane
    assert np.abs(track[:, 1] - lane.centre_d_m).max() <= room
    # past the obstacle it is back in its corridor, on its line
    assert nav.planner is nav._corridor
    past = track[track[:, 0] > 7.5]
    assert len(past) and np.abs(past[:, 1]).max() < 0.15
    # without the lane to go round in, the same pass reports its way blocked
    alone = Navigator(CFG, frame, 2.0, (Pass((0.0, 0.0), (9.0, 0.0)),))
    alone.replan(Pose2D(0.0, 0.0, 0.0, 0.0), seen, 0.0)
    t = alone.track(Pose2D(0.0, 0.0, 0.0, 0.0), seen, RUNNING, 0.02, 0.0)
    assert t.blocked and alone.detours == 0


def test_a_pass_with_its_corridor_clear_keeps_it():
    frame = RowFrame((0.0, 0.0), 90.0)
    seen = seen_with(np.zeros((0, 2)), np.zeros(0))
    nav = Navigator(CFG, frame, 2.0, (Pass((0.0, 0.0), (9.0, 0.0)),), detour=DetourLane(3.2, 0.6))
    track = np.array(drive(nav, seen, 40.0))
    assert nav.mission_done and nav.detours == 0
    assert np.abs(track[:, 1]).max() < 0.05


@pytest.mark.parametrize("index", [0, 1])
def test_an_outer_pass_knows_its_lane_in_its_own_frame(index):
    from mower_ctl.mission.blockgen import BlockSpec, block_geojson
    from mower_ctl.mission.geomap import map_from_geojson
    from mower_ctl.mission.plan import plan_mission

    m = map_from_geojson(block_geojson(BlockSpec(row_angle_deg=(0, 1, 0, 0))), "b")
    plan = plan_mission(m, CFG.mission, CFG.drives.track_width_m)
    p = plan.passes[index]
    width, centre = p.lane_in_drive_frame
    assert width <= p.lane.width_m + 1e-9
    assert width > p.drive_width_m  # wider than the mirrored corridor of an outer pass
    # both rows' trunks lie outside the band, faces included, at both ends of the pass
    for x, y, _ in (p.start_pose(), p.end_pose()):
        s, _ = p.lane.frame.to_row(x, y)
        for side, row in (("right", p.lane.right), ("left", p.lane.left)):
            e, n = p.lane.frame.to_enu(s, p.lane.d_at(side, s))
            d = p.drive_frame.to_row(e, n)[1]
            assert abs(d - centre) >= width / 2 + row.trunk_radius_m - 1e-9


def test_a_block_offers_a_detour_only_where_the_lane_is_wider_than_the_corridor():
    from mower_ctl.mission.blockgen import BlockSpec, block_geojson
    from mower_ctl.mission.drive import BlockNavigator
    from mower_ctl.mission.geomap import map_from_geojson
    from mower_ctl.mission.plan import plan_mission

    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, CFG.mission, CFG.drives.track_width_m)
    block = BlockNavigator(CFG, plan)
    offered = 0
    for i, p in enumerate(plan.passes):
        detour = block._pass_navigator(i).detour
        width, _ = p.lane_in_drive_frame
        if detour is None:
            continue
        offered += 1
        assert detour.width_m == width > p.drive_width_m
        # the pass's line lies inside the room the planner keeps from the band's edges
        assert abs(detour.centre_d_m) < width / 2 - CFG.control.half_width_m
    assert 0 < offered < len(plan.passes)  # the outer passes, not the centre ones

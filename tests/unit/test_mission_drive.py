"""The block navigator without the simulator: frames per pass, turns followed, hand-over."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from mower_base.messages import Pose2D
from mower_ctl.config import Config
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.drive import BlockNavigator
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission


def test_drive_frames_are_centred_on_each_pass_with_the_nearer_trunk_line_as_row():
    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec(row_angle_deg=(0, 1, 0, 0))), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    for p in plan.passes:
        f = p.drive_frame
        x1, y1, _ = p.end_pose()
        s, d = f.to_row(x1, y1)
        assert s == pytest.approx(p.length_m) and d == pytest.approx(0.0, abs=1e-9)
        # the outer passes: their near trunk line is clearance - edge overlap + cut / 2 away
        if p.index == 0:
            c = cfg.mission
            want = 2 * (c.trunk_clearance_m - c.edge_overlap_m + c.cut_width_m / 2)
            assert p.drive_width_m == pytest.approx(want, abs=0.02)
    nav = BlockNavigator(cfg, plan)
    assert nav.rows == plan.passes[0].drive_frame
    origin, bearing, width, trunks, trees = nav.lane_geometry
    assert width == plan.passes[0].lane.width_m
    lane = plan.passes[0].lane
    assert len(trunks) == len(lane.left.trees_enu_m) + len(lane.right.trees_enu_m) > 0
    assert math.isclose(bearing, plan.passes[0].frame.bearing_deg)


def test_progress_counts_the_passes_done_and_the_metres_along_this_one():
    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    nav = BlockNavigator(cfg, plan)
    x, y = plan.passes[0].drive_frame.to_enu(2.0, 0.0)
    pr = nav.progress(Pose2D(0.0, x, y, 0.0))
    total = sum(p.length_m for p in plan.passes)
    assert pr.pass_index == 0 and pr.passes == len(plan.passes)
    assert pr.done_m == pytest.approx(2.0) and pr.left_m == pytest.approx(total - 2.0)
    assert np.isfinite(pr.left_m)


def test_a_turn_is_followed_forward_with_its_rollout_ahead_for_the_safety_zones():
    from mower_ctl.safety import Decision, State

    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    nav = BlockNavigator(cfg, plan)
    nav._pass_ended(None, 10.0)  # pass 1 just ended (no scan: no touch-up)
    assert nav.turning and nav.rows == plan.passes[1].drive_frame
    turn = plan.turns[0]
    running = Decision(State.RUNNING, 1.0, (), True)
    k = len(turn.poses) // 3
    x, y, yaw = turn.poses[k, :3]
    for step in range(25):  # the limiter brings the speed up
        t = nav.track(Pose2D(10.0 + step * 0.02, x, y, yaw), None, running, 0.02, 10.0)
    left, right = t.wanted_mps
    assert min(left, right) > 0  # forward, the inner wheel too
    assert max(left, right) <= cfg.control.max_wheel_mps
    ref = nav.rows.to_enu_array(t.reference_sd)
    # the reference starts at the robot and runs along the turn ahead of it
    assert np.hypot(*(ref[0] - (x, y))) < 1e-6
    # ... then on along the pass line, where a robot not yet aligned keeps following it
    line = nav.rows.to_enu_array(np.column_stack([np.linspace(0, 1, 11), np.zeros(11)]))
    want = np.vstack([turn.poses[k:, :2], line])
    d = np.hypot(ref[1:, None, 0] - want[None, :, 0], ref[1:, None, 1] - want[None, :, 1])

    assert d.min(axis=1).max() < 0.02
    length = np.hypot(*np.diff(ref, axis=0).T).sum()
    left_m = np.hypot(*np.diff(want, axis=0).T).sum()
    assert length == pytest.approx(min(cfg.control.lookahead_m, left_m), abs=0.3)


def test_a_turn_is_followed_on_its_own_curvature_and_hands_over_aligned():
    """A unicycle driven by the navigator's wheel speeds, started 0.1 m off the turn: it
    closes on the path, stays within a few centimetres of it (pure pursuit at the 0.6 m
    look-ahead cuts the 0.8 m arcs by about 0.25 m) and reaches the pass aligned."""
    from mower_ctl.safety import Decision, State

    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    nav = BlockNavigator(cfg, plan)
    nav._pass_ended(None, 10.0)
    turn = plan.turns[0]
    running = Decision(State.RUNNING, 1.0, (), True)
    path = shapely.LineString(turn.poses[:, :2])
    x, y, yaw = turn.poses[0, :3]
    x, y = x - 0.1 * math.sin(yaw), y + 0.1 * math.cos(yaw)  # 0.1 m to the left
    dt, now, off, travelled = 0.02, 10.0, [], [0.0]
    for _ in range(int(3 * turn.length_m / cfg.mission.turn_speed_mps / dt)):
        t = nav.track(Pose2D(now, x, y, yaw), None, running, dt, now)
        if not nav.turning:
            break
        left, right = t.wanted_mps
        v, w = (left + right) / 2, (right - left) / cfg.drives.track_width_m
        x, y, yaw = x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw), yaw + w * dt
        off.append(path.distance(shapely.Point(x, y)))
        travelled.append(travelled[-1] + v * dt)
        now += dt
    assert not nav.turning, "the turn never handed over"
    lateral, heading_deg = nav.handover_errors[-1]
    assert nav.handovers_misaligned == 0
    assert lateral < 0.03 and heading_deg < 3.0
    assert max(o for o, s in zip(off, travelled[1:], strict=True) if s > 1.0) < 0.05


def test_far_off_a_turn_the_linear_law_gives_way_to_pure_pursuit():
    """0.5 m off the turn (after a pose reset, say) the law would ask 3 per metre, and from
    1.2 m a swing of 150 degrees or more: beyond TURN_LAW_MAX_OFFSET_M or
    TURN_LAW_MAX_HEADING_RAD it gives none, and the navigator pursues the path ahead."""
    from mower_ctl.mission.drive import TURN_LAW_MAX_HEADING_RAD, TURN_LAW_MAX_OFFSET_M
    from mower_ctl.navigate import row_pose
    from mower_ctl.safety import Decision, State

    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    nav = BlockNavigator(cfg, plan)
    nav._pass_ended(None, 10.0)
    x, y, yaw = plan.turns[0].poses[5, :3]
    running = Decision(State.RUNNING, 1.0, (), True)
    for off_m, turn_rad, law in ((0.1, 0.0, True), (0.5, 0.0, False), (0.0, 1.2, False)):
        nav._turn_i = 0
        px, py = x - off_m * math.sin(yaw), y + off_m * math.cos(yaw)
        pose = Pose2D(10.0, px, py, yaw + turn_rad)
        nav.track(pose, None, running, 0.02, 10.0)
        k = nav._turn_curvature(nav._turn_errors(row_pose(nav.rows, pose)))
        assert (k is not None) is law
        left, right = nav.track(pose, None, running, 0.02, 10.02).wanted_mps
        assert math.isfinite(left) and math.isfinite(right) and left + right > 0.0
    assert TURN_LAW_MAX_OFFSET_M < 0.5 and TURN_LAW_MAX_HEADING_RAD < 1.2
    # the summary's farthest off a turn's path counts the ticks pure pursuit followed too
    assert nav.turn_tracking_max_m == pytest.approx(0.5, abs=0.05)

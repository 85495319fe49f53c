"""The obstacle memory: what is not seen near the robot is kept until its place is seen free."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mower_ctl.config.lidar import ObstacleMemoryConfig
from mower_ctl.obstacles import ObstacleMemory

CFG = ObstacleMemoryConfig()
NONE = np.zeros((0, 2)), np.zeros(0)


def remembered(at=(3.0, 0.2), radius=0.2, t=0.0, cfg=CFG) -> ObstacleMemory:
    m = ObstacleMemory(cfg)
    m.update(np.array([at]), np.array([radius]), t)
    return m


def test_far_from_the_robot_time_alone_forgets():
    m = remembered()
    far = (3.0 - CFG.hold_range_m - 1.0, 0.0)
    m.update(*NONE, CFG.memory_s - 0.1, free=[False], robot_sd=far)
    assert len(m.items) == 1
    m.update(*NONE, CFG.memory_s + 0.1, free=[False], robot_sd=far)
    assert m.items == []


def test_near_the_robot_an_unseen_obstacle_is_kept_until_its_place_is_seen_free():
    m = remembered()
    near = (1.0, 0.0)  # 2 m short of it: a low obstacle below the lowest beam
    for t in np.arange(0.1, 60.0, 0.1):
        m.update(*NONE, float(t), free=[False], robot_sd=near)
    assert len(m.items) == 1 and m.held(60.0) == 1
    assert m.arrays()[1].tolist() == [0.2]
    m.update(*NONE, 60.1, free=[True], robot_sd=near)  # a beam reached the ground there
    assert m.items == []


def test_seen_free_once_it_is_forgotten_even_if_it_drops_out_of_view_again():
    m = remembered()
    m.update(*NONE, 1.0, free=[True], robot_sd=(1.0, 0.0))
    assert len(m.items) == 1  # still within memory_s
    m.update(*NONE, CFG.memory_s + 0.1, free=[False], robot_sd=(1.0, 0.0))
    assert m.items == []


def test_seen_again_after_seen_free_it_is_held_again():
    m = remembered()
    m.update(*NONE, 1.0, free=[True], robot_sd=(1.0, 0.0))
    m.update(np.array([[3.05, 0.2]]), np.array([0.2]), 2.0)  # a person stepped back in
    m.update(*NONE, 2.0 + CFG.memory_s + 0.1, free=[False], robot_sd=(1.0, 0.0))
    assert len(m.items) == 1


def test_without_the_robot_position_nothing_is_held():
    m = remembered()
    m.update(*NONE, CFG.memory_s + 0.1)
    assert m.items == []


def test_hold_range_zero_is_the_old_time_only_memory():
    m = remembered(cfg=dataclasses.replace(CFG, hold_range_m=0.0))
    m.update(*NONE, CFG.memory_s + 0.1, free=[False], robot_sd=(1.0, 0.0))
    assert m.items == []


def test_a_partial_view_never_shrinks_what_is_remembered():
    # the robot closes in on a 0.18 m box: the lowest beam grazes less and less of its top
    m = remembered(radius=0.18)
    for k, r in enumerate((0.15, 0.11, 0.08, 0.04)):
        m.update(np.array([[3.0, 0.2 + 0.01 * k]]), np.array([r]), 0.1 * (k + 1))
    assert m.arrays()[1].tolist() == [0.18]
    m.update(np.array([[3.0, 0.2]]), np.array([0.25]), 1.0)  # a fuller view grows it
    assert m.arrays()[1].tolist() == [0.25]


def test_free_marks_follow_the_order_of_the_arrays():
    m = ObstacleMemory(CFG)
    m.update(np.array([[3.0, 0.0], [3.0, 1.5]]), np.array([0.2, 0.2]), 0.0)
    m.update(*NONE, CFG.memory_s + 0.1, free=[False, True], robot_sd=(1.0, 0.0))
    assert m.arrays()[0].tolist() == [[3.0, 0.0]]
    with pytest.raises(ValueError):
        m.update(*NONE, CFG.memory_s + 0.2, free=[False, True], robot_sd=(1.0, 0.0))


def test_the_sight_stage_sees_a_place_free_by_the_ground_returns_inside_it():
    from mower_base.messages import Pose2D
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.geo import RowFrame
    from mower_ctl.perception import RowGeometry
    from mower_ctl.sight import Sight

    site = World()
    rows = RowFrame.from_world(site)
    sight = Sight(Config(), rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    # two obstacles 3 m and 4 m ahead of a robot at s = 1 (the row's axis along +x here),
    # and one beyond the hold range
    x0, y0 = rows.to_enu(1.0, 0.0)
    pose = Pose2D(0.0, float(x0), float(y0), rows.yaw_rad, sigma_xy_m=0.02)
    sight.memory.update(np.array([[4.0, 0.0], [5.0, 1.0], [12.0, 0.0]]), np.full(3, 0.2), 0.0)
    sight.memory_changed()
    ground = np.array(
        [[3.05, 0.02], [2.95, -0.05], [2.5, 0.0],  # inside the first (vehicle x = s - 1)
         [4.25, 1.0], [3.8, 1.0],                  # just outside the second
         [11.0, 0.0], [11.05, 0.0]],               # inside the far one
        dtype=np.float32,
    )  # fmt: skip
    free = sight._seen_free(ground, pose, rows.to_row(x0, y0))
    assert free.tolist() == [True, False, False]  # the far one is time's to forget
    assert sight._seen_free(ground[:1], pose, rows.to_row(x0, y0)).tolist() == [False] * 3


def test_an_unseen_remembered_obstacle_occupies_the_zone_its_disc_reaches_into():
    from mower_base.messages import Pose2D
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.geo import RowFrame
    from mower_ctl.perception import RowGeometry
    from mower_ctl.sight import Sight, zone_polygon

    site = World()
    rows = RowFrame.from_world(site)
    cfg = Config()
    sight = Sight(cfg, rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    x0, y0 = rows.to_enu(0.0, 0.0)
    pose = Pose2D(0.0, float(x0), float(y0), rows.yaw_rad, sigma_xy_m=0.02)
    stop = zone_polygon(cfg.safety.stop_zone, None)  # straight ahead: x 0.5 to 1.4
    half = cfg.safety.stop_zone.half_width_m
    # a disc whose centre is beside the zone but whose rim reaches in; one that stays out;
    # one straight ahead
    sight.memory.update(
        np.array([[1.0, half + 0.15], [1.0, -half - 0.25], [1.0, 0.0]]), np.full(3, 0.2), 0.0
    )
    sight.memory_changed()
    assert sight.unseen_in(stop, pose, np.array([True, False, False]))
    assert not sight.unseen_in(stop, pose, np.array([False, True, False]))
    assert sight.unseen_in(stop, pose, np.array([False, False, True]))
    assert sight.memory.unseen(0.0).tolist() == [False] * 3  # seen in the scan at 0.0
    assert sight.memory.unseen(0.1).tolist() == [True] * 3

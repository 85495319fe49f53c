"""The obstacle memory: what is not seen near the robot is kept until its place is seen free."""

from __future__ import annotations

import dataclasses
import math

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


def perceived(ground_xy, nonground_xyz=None):
    """A scan's perception with only what the free test reads: flat ground at z = 0."""
    from mower_ctl.perception import GroundPlane, PerceptionResult

    ng = np.zeros((0, 3), np.float32) if nonground_xyz is None else nonground_xyz
    return PerceptionResult(
        0.0, (), (), GroundPlane(0.0, 0.0, 0.0, 10), np.asarray(ng, np.float32), 0, 0,
        ground_xy_vehicle=np.asarray(ground_xy, np.float32),
    )  # fmt: skip


def test_the_tallest_height_seen_is_kept():
    m = ObstacleMemory(CFG)
    m.update(np.array([[3.0, 0.2]]), np.array([0.2]), 0.0, heights=np.array([1.6]))
    m.update(np.array([[3.05, 0.2]]), np.array([0.2]), 0.1, heights=np.array([0.9]))
    assert m.heights().tolist() == [1.6] and m.last_seen().tolist() == [0.1]
    assert remembered().heights().tolist() == [0.0]  # not given: not known


def test_rays_crossing_counts_beams_that_went_through_a_place_below_a_height():
    from mower_ctl.obstacles import rays_crossing

    sensor, h_s = (0.0, 0.0), 0.9
    # a disc 2 m out: ground returns at 4 m on its bearing pass it at 0.45 m; at 2.5 m, at
    # 0.18 m; at 4 m but 0.6 m aside they miss it; one nearer than the disc proves nothing
    pts = np.array([[4.0, 0.0], [4.0, 0.05], [2.5, 0.0], [4.0, 0.6], [1.5, 0.0]])
    h = np.zeros(len(pts))
    n = rays_crossing(pts, h, sensor, h_s, (2.0, 0.0), 0.25, 0.12, 1.5)
    assert n == 3
    assert rays_crossing(pts, h, sensor, h_s, (2.0, 0.0), 0.25, 0.12, 0.3) == 1  # only 0.18
    assert rays_crossing(pts, h, sensor, h_s, (2.0, 0.0), 0.25, 0.3, 1.5) == 2  # not 0.18
    # a return high on a trunk behind it: the ray crossed at 0.9 + (1.2 - 0.9) * 0.5
    assert rays_crossing(np.array([[4.0, 0.0]]), np.array([1.2]), sensor, h_s,
                         (2.0, 0.0), 0.25, 0.12, 1.0) == 0  # fmt: skip
    assert rays_crossing(np.array([[4.0, 0.0]]), np.array([1.2]), sensor, h_s,
                         (2.0, 0.0), 0.25, 0.12, 1.1) == 1  # fmt: skip


def sight_at_row_start():
    """A sight stage in the default row frame and a robot at its origin, along the row."""
    from mower_base.messages import Pose2D
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.geo import RowFrame
    from mower_ctl.perception import RowGeometry
    from mower_ctl.sight import Sight

    site = World()
    rows = RowFrame.from_world(site)
    cfg = Config()
    sight = Sight(cfg, rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    x0, y0 = rows.to_enu(0.0, 0.0)
    pose = Pose2D(0.0, float(x0), float(y0), rows.yaw_rad, sigma_xy_m=0.02)
    return sight, cfg, rows, pose, (x0, y0)


def looked_at(height_m, ground_xy, nonground_xyz=None, missed_s=1.0, person=False):
    """A robot at s = 0 remembers one obstacle 1.9 m ahead, tall ``height_m``, last seen
    ``missed_s`` ago (``person``: it could have been one); what this scan's ground (and
    non-ground) returns make of it."""
    sight, cfg, rows, pose, (x0, y0) = sight_at_row_start()
    at = 1.9 + cfg.lidar.mount.x_m  # vehicle x of a place 1.9 m ahead of the sensor
    sight.memory.update(
        np.array([[at, 0.0]]), np.array([0.25]), 0.0, np.array([person]), heights=[height_m]
    )
    res = perceived(ground_xy, nonground_xyz)
    return sight._seen_free(res, pose, rows.to_row(x0, y0), missed_s).tolist()[0], cfg, at


def behind_it(cfg, at, n=8):
    """Ground returns beyond the place on its bearing, where the lowest beams meet the
    ground (3.4 m and on for a VLP-16 0.9 m up): none of them inside it."""
    xs = cfg.lidar.mount.x_m + np.linspace(3.4, 6.0, n)
    return np.column_stack([xs, np.linspace(-0.05, 0.05, n)])


def test_a_tall_obstacle_taken_away_from_where_no_beam_reaches_the_ground_is_seen_gone():
    """A post 1.9 m ahead of the sensor, nearer than the lowest beam meets the ground, is
    taken away: with ground returns alone its place is never seen free."""
    _, cfg, at = looked_at(1.7, np.zeros((0, 2)))
    ground = behind_it(cfg, at)
    assert looked_at(1.7, ground)[0]  # beams crossed its place at 0.4 m and below its top
    assert not looked_at(1.7, ground, missed_s=0.1)[0]  # one scan missed is not gone


def test_a_person_who_dropped_out_of_the_scans_near_the_robot_stays_remembered():
    """The same rays cross the place above a person who lay down there (0.4 m at 1.9 m):
    no proof that they are gone. One who walks away is followed out by the detections."""
    _, cfg, at = looked_at(1.7, np.zeros((0, 2)))
    assert not looked_at(1.7, behind_it(cfg, at), person=True)[0]


def test_a_low_obstacle_below_the_beams_or_an_unseen_place_stays_remembered():
    _, cfg, at = looked_at(1.7, np.zeros((0, 2)))
    ground = behind_it(cfg, at)
    assert not looked_at(0.35, ground)[0]  # the beams pass over a 0.35 m box at 1.9 m
    assert not looked_at(0.0, ground)[0]  # a height not known
    assert not looked_at(1.7, np.zeros((0, 2)))[0]  # nothing came back from beyond it
    aside = ground + np.array([0.0, 1.0])
    assert not looked_at(1.7, aside)[0]  # returns on another bearing prove nothing
    # something still stands there (a return inside its disc, below its top)
    inside = np.array([[at + 0.1, 0.0, 0.8]], np.float32)
    assert not looked_at(1.7, ground, inside)[0]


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
    free = sight._seen_free(perceived(ground), pose, rows.to_row(x0, y0), 0.0)
    assert free.tolist() == [True, False, False]  # the far one is time's to forget
    one = perceived(ground[:1])
    assert sight._seen_free(one, pose, rows.to_row(x0, y0), 0.0).tolist() == [False] * 3


def test_an_unseen_remembered_obstacle_occupies_the_zone_its_disc_reaches_into():
    from mower_ctl.sight import zone_polygon

    sight, cfg, _, pose, _ = sight_at_row_start()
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


@pytest.mark.parametrize("state", ["RUNNING", "PAUSED", "IDLE", "STOPPED"])
def test_the_zones_follow_the_path_while_on_the_pass_paused_as_running(state):
    """An obstacle on a path that bends left, beside the straight-ahead zone: it occupies the
    stop zone running and paused alike (straight ahead while paused, the zone emptied as the
    robot stopped and filled as it went on: a stop and a start every resume delay)."""
    from mower_ctl.navigate import zone_path
    from mower_ctl.safety import State
    from mower_ctl.sight import zone_polygon

    sight, cfg, rows, pose, _ = sight_at_row_start()
    s = np.linspace(0.0, 3.0, 31)
    bend_sd = np.column_stack([s, 0.5 * s**2])  # row frame: d grows to the left
    half = cfg.safety.stop_zone.half_width_m
    on_bend_sd = np.array([[1.05, 0.5 * 1.05**2]])  # 0.55 m left, 1.24 m along the bend
    assert on_bend_sd[0, 1] - 0.05 > half  # its rim outside the straight zone
    sight.memory.update(on_bend_sd, np.array([0.05]), 0.0)
    sight.memory_changed()
    path = zone_path(State(state), bend_sd, pose, rows)
    inside = sight.unseen_in(zone_polygon(cfg.safety.stop_zone, path), pose, np.array([True]))
    on_pass = state in ("RUNNING", "PAUSED")
    assert (path is not None) == on_pass and inside == on_pass
    assert zone_path(State(state), None, pose, rows) is None  # no rollout: straight ahead


ROBOT = (0.0, 0.2)  # on the obstacle's line, 3 m short of it


def closing_in(m: ObstacleMemory, views: int, persons=None, partial=True, robot=ROBOT) -> None:
    """The robot closes in: each view's centre 3 cm farther away (the far side of the top)."""
    for k in range(1, views + 1):
        m.update(
            np.array([[3.0 + 0.03 * k, 0.2]]),
            np.array([0.2]),
            0.1 * k,
            persons,
            robot_sd=robot,
            partial=np.array([partial]),
        )


def test_views_in_part_do_not_move_what_was_seen_whole_away_from_the_robot():
    # campaign seed 1 orchard 149: smoothed in, such views walked a 0.53 m cylinder's disc
    # 0.27 m away from it, and the robot drove into its real place
    m = remembered()  # seen whole at (3.0, 0.2)
    closing_in(m, 10)
    assert m.arrays()[0][0].tolist() == [3.0, 0.2] and m.arrays()[1].tolist() == [0.2]
    assert m.items[0].last_seen_s == pytest.approx(1.0) and m.items[0].hits == 11
    # without the robot's place nothing says which way is away: the place stays
    alone = remembered()
    closing_in(alone, 10, robot=None)
    assert alone.arrays()[0][0].tolist() == [3.0, 0.2]


def test_a_view_in_part_moves_it_sideways_and_towards_the_robot():
    a = CFG.alpha
    m = remembered()
    for t, at, want in (
        (0.1, (3.0, 0.3), (3.0, 0.2 + a * 0.1)),  # sideways (a thing pushed, the pose's drift)
        (0.2, (2.9, 0.2 + a * 0.1), (3.0 - a * 0.1, 0.2 + a * 0.1)),  # towards the robot
        (0.3, (3.2, 0.2 + a * 0.1), (3.0 - a * 0.1, 0.2 + a * 0.1)),  # away: not at all
    ):
        m.update(np.array([at]), np.array([0.2]), t, robot_sd=ROBOT, partial=np.array([True]))
        assert m.arrays()[0][0].tolist() == pytest.approx(want, abs=1e-3)


def test_views_in_part_that_wander_past_match_m_still_refresh_what_was_seen_whole():
    # campaign seed 1 orchard 14: one scan split a 0.49 m cylinder's top into two views in
    # part, one 0.352 m from the remembered centre (match_m 0.35): it became a second item,
    # the later views (farther off each scan) refreshed that one and walked it away, and the
    # one seen whole, no longer refreshed, was held where it stood, in the stop zone for good
    m = remembered(radius=0.25)  # seen whole at (3.0, 0.2)
    split = np.array([[3.05, 0.2], [3.352, 0.24]])
    m.update(split, np.array([0.23, 0.15]), 0.1, robot_sd=ROBOT, partial=np.array([True, True]))
    for k in range(1, 6):  # each view farther off, beyond match_m of the whole one
        at = np.array([[3.3 + 0.05 * k, 0.22]])
        m.update(at, np.array([0.24]), 0.1 + 0.1 * k, robot_sd=ROBOT, partial=np.array([True]))
    assert len(m.items) == 1 and m.items[0].hits == 8 and m.items[0].last_seen_s == 0.6
    assert m.arrays()[0][0, 0] <= 3.0  # not moved away: sideways by the smoothing at most
    # a view in part beyond its radius + match_m is something else
    m.update(np.array([[3.0 + 0.25 + CFG.match_m + 0.01, 0.2]]), np.array([0.2]), 0.7,
             robot_sd=ROBOT, partial=np.array([True]))  # fmt: skip
    assert len(m.items) == 2
    # a whole view is matched within match_m alone, as what was seen only in part is
    whole = remembered(radius=0.25)
    whole.update(np.array([[3.0 + CFG.match_m + 0.01, 0.2]]), np.array([0.25]), 0.1,
                 robot_sd=ROBOT)  # fmt: skip
    assert len(whole.items) == 2
    part = ObstacleMemory(CFG)
    part.update(np.array([[3.0, 0.2]]), np.array([0.25]), 0.0, partial=np.array([True]))
    part.update(np.array([[3.0 + CFG.match_m + 0.01, 0.2]]), np.array([0.25]), 0.1,
                robot_sd=ROBOT, partial=np.array([True]))  # fmt: skip
    assert len(part.items) == 2


def test_the_wider_match_of_a_view_in_part_reaches_only_beyond_it_and_never_for_people():
    """A view in part lies beyond the obstacle from the robot: the match reaches its radius
    and match_m farther only that way. Another low obstacle beside a remembered one, seen in
    part (a read-only review: within radius + match_m of it, its views took the first one's
    place), stays an obstacle of its own and the first stays where it is; so does a person
    beside an obstacle, and an obstacle beside a remembered person."""
    off = 0.25 + 0.30  # within the remembered one's radius and match_m, beyond match_m
    for person_view, person_item in ((False, False), (True, False), (False, True)):
        m = ObstacleMemory(CFG)
        m.update(np.array([[3.0, 0.2]]), np.array([0.25]), 0.0,
                 persons=np.array([person_item]), robot_sd=ROBOT)  # fmt: skip
        for k in range(10):  # beside it, across the robot's line of sight
            m.update(np.array([[3.0, 0.2 + off]]), np.array([0.1]), 0.1 * (k + 1),
                     persons=np.array([person_view]), robot_sd=ROBOT,
                     partial=np.array([True]))  # fmt: skip
        assert len(m.items) == 2, (person_view, person_item)
        first = m.arrays()[0][0]
        assert first.tolist() == [3.0, 0.2]  # not moved by the other's views
    # the same offset beyond it from the robot is a view in part of it: refreshed, not moved
    m = remembered(radius=0.25)
    m.update(np.array([[3.0 + off, 0.2]]), np.array([0.1]), 0.1, robot_sd=ROBOT,
             partial=np.array([True]))  # fmt: skip
    assert len(m.items) == 1 and m.items[0].last_seen_s == 0.1
    assert m.arrays()[0][0].tolist() == [3.0, 0.2]
    # ... and not without a robot place to take "beyond" from, nor with a NaN one (a stale
    # or broken pose): within match_m alone, and nothing remembered becomes NaN
    for robot in (None, (math.nan, 0.2)):
        m = remembered(radius=0.25)
        m.update(np.array([[3.0 + off, 0.2]]), np.array([0.1]), 0.1, robot_sd=robot,
                 partial=np.array([True]))  # fmt: skip
        assert len(m.items) == 2, robot
        assert np.isfinite(m.arrays()[0]).all() and m.arrays()[0][0].tolist() == [3.0, 0.2]


def test_the_first_whole_view_places_what_was_seen_only_in_part_and_a_person_is_followed():
    m = ObstacleMemory(CFG)
    m.update(np.array([[3.0, 0.2]]), np.array([0.2]), 0.0, partial=np.array([True]))
    closing_in(m, 10)
    assert m.arrays()[0][0, 0] > 3.1  # only views in part: the best there is, smoothed
    m.update(np.array([[2.95, 0.2]]), np.array([0.2]), 1.1, robot_sd=ROBOT)
    assert m.arrays()[0][0].tolist() == [2.95, 0.2] and m.items[0].whole
    # a whole view again (the robot backed off) is smoothed in as before
    m.update(np.array([[3.05, 0.2]]), np.array([0.2]), 1.2, robot_sd=ROBOT)
    assert m.arrays()[0][0, 0] == pytest.approx(2.95 + CFG.alpha * 0.1)
    person = remembered()
    closing_in(person, 10, persons=np.array([True]))
    assert person.arrays()[0][0].tolist() == pytest.approx([3.3, 0.2])  # the last view


def test_the_sight_stage_takes_a_near_face_within_the_lowest_beams_reach_as_a_view_in_part():
    from mower_base.messages import Pose2D
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.config.lidar import blind_reach_m, seen_whole_from_m
    from mower_ctl.geo import RowFrame, enu_to_vehicle_xy
    from mower_ctl.perception import RowGeometry
    from mower_ctl.sight import Sight

    cfg = Config()
    lidar = cfg.lidar
    whole_m = seen_whole_from_m(lidar.model, lidar.mount, cfg.perception.ground_threshold_m)
    # a VLP-16 0.9 m up: its lowest beam passes over a return 12 cm off the ground to 2.9 m
    assert whole_m == pytest.approx(
        blind_reach_m(lidar.model, lidar.mount, cfg.perception.ground_threshold_m) + 0.5
    )
    assert 3.0 < whole_m < 4.0
    site = World()
    rows = RowFrame.from_world(site)
    sight = Sight(cfg, rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    x0, y0 = rows.to_enu(1.0, 0.0)
    pose = Pose2D(0.0, float(x0), float(y0), rows.yaw_rad)
    sensor_s = 1.0 + lidar.mount.x_m  # the sensor ahead of the robot's centre, on the axis
    # near faces 5 cm inside and 5 cm beyond the reach, and one far ahead
    centres_s = [sensor_s + whole_m - 0.05 + 0.2, sensor_s + whole_m + 0.05 + 0.2, 12.0]
    world = [tuple(map(float, rows.to_enu(s, 0.0))) for s in centres_s]
    local = enu_to_vehicle_xy(np.array(world), pose.x_m, pose.y_m, pose.yaw_rad).tolist()
    assert sight._partial(local, np.full(3, 0.2)).tolist() == [True, False, False]
    assert sight._partial([], np.zeros(0)).tolist() == []


def test_a_view_in_part_with_no_place_for_the_robot_leaves_the_place_as_it_is():
    # a NaN robot place (a pose gone bad) gives no direction: the place is kept, not NaN
    m = remembered()
    m.update(np.array([[3.1, 0.3]]), np.array([0.2]), 0.1, robot_sd=(math.nan, 0.2),
             partial=np.array([True]))  # fmt: skip
    assert m.arrays()[0][0].tolist() == [3.0, 0.2] and m.items[0].last_seen_s == 0.1

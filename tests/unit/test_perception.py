"""Perception on simulated scans of the paper's field scenario 1 (and variants)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drivers import vlp16
from mower_base.messages import Pose2D
from mower_ctl import perception as P
from mower_ctl.config.lidar import MountPose, PerceptionConfig
from mower_ctl.config.planner import PAPER_SETS
from mower_ctl.config.scenario import scenario_from_mapping
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.world import OrchardWorld

PAPER_FIELD_1 = [(4.0, 0.6), (8.0, -0.8), (12.0, 0.5), (16.0, -1.0)]
MOUNT = MountPose()
CFG = PerceptionConfig()


def scenario(obstacles=PAPER_FIELD_1, slope_deg=0.0, extra=()):
    obs = [{"at": list(o)} for o in obstacles] + list(extra)
    return scenario_from_mapping(
        {
            "name": "paper_field_1",
            "planner": "paper_field",
            "row": {"width_m": 4.0},
            "start": [0, 0],
            "goal": [20, 0],
            "obstacles": obs,
            "world": {
                "row_origin_enu_m": [5.0, -3.0],
                "row_bearing_deg": 30.0,
                "tree_spacing_m": 2.0,
                "trunk_radius_m": 0.1,
                "row_length_m": 25.0,
                "ground_slope_deg": slope_deg,
            },
        },
        planner_sets=PAPER_SETS,
    )


def scan_from(
    world: OrchardWorld, s0: float, d0: float = 0.0, extra_pitch_deg: float = 0.0, seed: int = 0
):
    """One decoded revolution from a vehicle at (s0, d0) heading along +s on the ground."""
    vx, vy = world.frame.to_enu(s0, d0)
    yaw = world.frame.yaw_rad
    grade = math.tan(math.radians(world.ground_slope_deg))
    # on the slope the vehicle pitches nose-up uphill (negative pitch about y-left), plus extra
    pitch = -math.atan(grade) + math.radians(extra_pitch_deg)
    r = P.rotation_zyx(0.0, pitch, yaw)
    p = np.array([float(vx), float(vy), grade * s0]) + r @ np.array([MOUNT.x_m, 0.0, MOUNT.z_m])
    em = LidarEmitter(world, send=False, seed=seed, range_noise_m=0.01)
    pts = vlp16.decode_packets(em.render(0.0, 0.1, SensorPose(*p, 0.0, pitch, yaw)))
    return pts, Pose2D(0.0, float(vx), float(vy), yaw), pitch


def row_coords(rows: P.RowGeometry, obs) -> np.ndarray:
    if not obs:
        return np.empty((0, 2))
    s, d = rows.to_row(np.array([o.x_m for o in obs]), np.array([o.y_m for o in obs]))
    return np.column_stack([s, d])


@pytest.mark.parametrize("s0", [0.0, 6.0, 10.0])
def test_paper_field_1_obstacles_and_rows(s0):
    sc = scenario()
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, _ = scan_from(world, s0)
    res = P.perceive(pts, pose, MOUNT, CFG, rows)
    found = row_coords(rows, res.obstacles)
    truth = np.array([o for o in PAPER_FIELD_1 if o[0] > s0 + CFG.roi_x_min_m + 0.5])  # in ROI
    assert len(truth) >= 3
    # every obstacle ahead found within 0.1 m of its true centre, and nothing else reported
    dist = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    assert len(found) == len(truth)
    assert np.all(dist.min(axis=0) < 0.1), dist.min(axis=0)
    assert np.all(dist.min(axis=1) < 0.1)
    for o in res.obstacles:
        assert 0.05 < o.radius_m < 0.2 and 0.5 < o.height_m <= 1.05 and o.points >= 3
    # every trunk in view below the overhead height is a row member; members are trunks (a
    # trunk seen only above it, its foot behind an obstacle, is not: nothing seen stands)
    members = row_coords(rows, res.row_members)
    xyz = P._to_vehicle_columns(pts["x"], pts["y"], pts["z"], MOUNT, 0.0, 0.0)
    low = xyz[:, (xyz[2] > CFG.ground_threshold_m) & (xyz[2] < CFG.overhead_m)]
    s_low, d_low = rows.to_row(*P.vehicle_to_world_xy(low[:2].T.astype(float), pose).T)
    trunks = np.array([
        (t.s_m, t.d_m) for t in world.trunks
        if s0 - 2.0 <= t.s_m <= s0 + 18.0
        and np.count_nonzero(np.hypot(s_low - t.s_m, d_low - t.d_m) < 0.3) >= 1
    ])  # fmt: skip
    assert len(trunks) >= 12
    dm = np.linalg.norm(members[:, None, :] - trunks[None, :, :], axis=2)
    assert np.all(dm.min(axis=0) < 0.1), trunks[dm.min(axis=0) >= 0.1]
    all_trunks = np.array([(t.s_m, t.d_m) for t in world.trunks])
    assert np.all(np.linalg.norm(members[:, None] - all_trunks[None], axis=2).min(axis=1) < 0.15)
    assert not res.ground.fallback and res.ground.tilt_deg < 1.0


@pytest.mark.parametrize(
    ("slope_deg", "pitch_deg"), [(0.0, 0.0), (4.0, 0.0), (0.0, -3.0), (-5.0, 3.0)]
)
def test_no_obstacle_on_empty_ground_even_sloped_or_pitched(slope_deg, pitch_deg):
    sc = scenario(obstacles=[], slope_deg=slope_deg)
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    for s0 in (0.0, 8.0):
        pts, pose, _ = scan_from(world, s0, extra_pitch_deg=pitch_deg, seed=int(s0))
        # the robot's pitch is NOT given: the ground plane fit must absorb it
        res = P.perceive(pts, pose, MOUNT, CFG, rows)
        assert res.obstacles == ()
        assert len(res.row_members) >= 16
        # ground removal: no non-ground point left in the lane between the trunk rows
        w = P.vehicle_to_world_xy(res.nonground_vehicle[:, :2].astype(float), pose)
        _, d = rows.to_row(w[:, 0], w[:, 1])
        assert np.count_nonzero(np.abs(d) < 1.7) == 0
        assert res.points_ground > 0.6 * res.points_in
        assert abs(res.ground.tilt_deg - abs(pitch_deg)) < 1.0


def test_sloped_and_pitched_with_imu_pitch_finds_obstacles():
    sc = scenario(slope_deg=-5.0)
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, pitch = scan_from(world, 2.0, extra_pitch_deg=3.0)
    res = P.perceive(pts, pose, MOUNT, CFG, rows, pitch_rad=pitch)
    found = row_coords(rows, res.obstacles)
    truth = np.array(PAPER_FIELD_1)
    dist = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    assert len(found) == 4 and np.all(dist.min(axis=0) < 0.1)
    # the decoder's structured points and the same x, y, z as an (N, 3) array: one result
    plain = P.perceive(P.xyz_of(pts), pose, MOUNT, CFG, rows, pitch_rad=pitch)
    assert plain.obstacles == res.obstacles and plain.row_members == res.row_members
    assert np.array_equal(plain.nonground_vehicle, res.nonground_vehicle)


def test_box_and_large_cylinder_centres_and_radii():
    extra = [
        {"at": [5.0, -0.9], "radius_m": 0.3, "height_m": 0.8, "shape": "box"},
        {"at": [9.0, 0.7], "radius_m": 0.4, "height_m": 1.2},
    ]
    sc = scenario(obstacles=[], extra=extra)
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, _ = scan_from(world, 0.0, d0=0.3)
    res = P.perceive(pts, pose, MOUNT, CFG, rows)
    found = row_coords(rows, res.obstacles)
    assert len(found) == 2
    for (s, d), r in (((5.0, -0.9), 0.3), ((9.0, 0.7), 0.4)):
        i = int(np.argmin(np.hypot(found[:, 0] - s, found[:, 1] - d)))
        assert math.hypot(found[i, 0] - s, found[i, 1] - d) < 0.1
        assert abs(res.obstacles[i].radius_m - r) < 0.12


def test_zone_query_counts_points_in_a_vehicle_polygon():
    sc = scenario()
    world = OrchardWorld.from_scenario(sc)
    pts, pose, _ = scan_from(world, 0.0)
    res = P.perceive(pts, pose, MOUNT, CFG, P.RowGeometry.from_scenario(sc))
    # obstacle (4, 0.6): vehicle frame (4, 0.6) with the vehicle at (0, 0) heading along +s
    around = np.array([[3.5, 0.2], [4.5, 0.2], [4.5, 1.0], [3.5, 1.0]])
    n_obstacle = P.zone_count(res, around)
    assert n_obstacle == int(
        np.count_nonzero(
            (np.abs(res.nonground_vehicle[:, 0] - 4.0) < 0.5)
            & (res.nonground_vehicle[:, 1] > 0.2)
            & (res.nonground_vehicle[:, 1] < 1.0)
        )
    )
    assert n_obstacle > 50
    empty = np.array([[1.0, -0.5], [3.0, -0.5], [3.0, 0.5], [1.0, 0.5]])
    assert P.zone_count(res, empty) == 0


def test_points_in_polygon_concave_and_degenerate():
    # an L shape: the notch (1.5, 1.5) is outside
    poly = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    xy = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [3, 3], [-0.1, 0.5]])
    assert P.points_in_polygon(xy, poly).tolist() == [True, True, True, False, False, False]
    assert not P.points_in_polygon(xy, poly[:2]).any()
    assert P.zone_count(np.empty((0, 3)), poly) == 0


def test_fit_ground_recovers_a_tilted_plane_under_clutter():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 20, 6000)
    y = rng.uniform(-6, 6, 6000)
    z = 0.05 * x - 0.02 * y + 0.1 + rng.normal(0, 0.01, x.size)
    z[:1500] += rng.uniform(0.3, 2.0, 1500)  # objects standing on it
    plane = P.fit_ground(np.column_stack([x, y, z]).astype(np.float32), CFG)
    assert plane.a == pytest.approx(0.05, abs=0.005) and plane.b == pytest.approx(-0.02, abs=0.005)
    assert plane.c == pytest.approx(0.1, abs=0.03)
    flat = P.fit_ground(np.zeros((2, 3), np.float32), CFG)
    assert flat.fallback


def test_mount_transform_and_world_transform():
    m = MountPose(x_m=0.5, y_m=0.1, z_m=1.0, yaw_deg=90.0)
    v = P.sensor_to_vehicle(np.array([[1.0, 0.0, 0.0]], np.float32), m)
    assert np.allclose(v, [[0.5, 1.1, 1.0]], atol=1e-6)
    w = P.vehicle_to_world_xy(np.array([[1.0, 0.0]]), Pose2D(0.0, 2.0, 3.0, math.pi / 2))
    assert np.allclose(w, [[2.0, 4.0]])
    rows = P.RowGeometry(0.0, 0.0, 90.0, 4.0)  # +s = east
    s, d = rows.to_row(3.0, 1.0)
    assert (float(s), float(d)) == pytest.approx((3.0, 1.0))


def test_sim_sensor_pose_and_perception_transforms_agree():
    sc = scenario()
    world = OrchardWorld.from_scenario(sc)
    mount = MountPose(x_m=0.6, y_m=-0.1, z_m=1.1, roll_deg=1.0, pitch_deg=4.0, yaw_deg=2.0)
    roll, pitch, yaw = 0.02, -0.04, 0.7
    sp = SensorPose.from_vehicle(3.0, 4.0, 0.0, yaw, mount, roll, pitch)
    pts = vlp16.decode_packets(LidarEmitter(world, send=False).render(0.0, 0.1, sp))
    xyz = P.xyz_of(pts).astype(float)
    enu_sim = xyz @ sp.rotation().T + [sp.x_m, sp.y_m, sp.z_m]
    veh = P.sensor_to_vehicle(P.xyz_of(pts), mount, roll, pitch)
    enu_perc = P.vehicle_to_world_xy(veh[:, :2].astype(float), Pose2D(0.0, 3.0, 4.0, yaw))
    assert np.abs(enu_perc - enu_sim[:, :2]).max() < 1e-3
    assert np.abs(veh[:, 2] - enu_sim[:, 2]).max() < 1e-3  # levelled height above the datum


def test_moving_vehicle_scan_is_deskewed():
    sc = scenario()
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    yaw, speed = world.frame.yaw_rad, 1.5  # m/s: 15 cm during one revolution
    a = world.frame.to_enu(0.0, 0.0)
    b = world.frame.to_enu(speed * 0.1, 0.0)
    pa = SensorPose.from_vehicle(float(a[0]), float(a[1]), 0.0, yaw, MOUNT)
    pb = SensorPose.from_vehicle(float(b[0]), float(b[1]), 0.0, yaw, MOUNT)
    pts = vlp16.decode_packets(LidarEmitter(world, send=False).render(0.0, 0.1, pa, pb))
    pose = Pose2D(5.0, float(a[0]), float(a[1]), yaw, speed_mps=speed)  # the pose at t = 0

    def worst(res):
        found = row_coords(rows, res.obstacles)
        truth = np.array(PAPER_FIELD_1)
        assert len(found) == 4
        return np.linalg.norm(found[:, None] - truth[None], axis=2).min(axis=0).max()

    skewed = worst(P.perceive(pts, pose, MOUNT, CFG, rows))
    fixed = worst(P.perceive(pts, pose, MOUNT, CFG, rows, scan_stamp_s=5.0))
    assert skewed > 0.05  # the uncorrected centres are off by up to the distance driven
    assert fixed < 0.05


def test_zone_count_box_prefilter_counts_what_the_polygon_test_counts():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-6, 6, size=(5000, 3))
    for _ in range(20):
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(0.5, 4.0, k)
        poly = np.column_stack([rng.uniform(-2, 2) + r * np.cos(ang), r * np.sin(ang)])
        want = int(np.count_nonzero(P.points_in_polygon(pts[:, :2], poly)))
        assert P.zone_count(pts, poly) == want
        assert want > 0


@pytest.mark.parametrize("speed, yaw_rate", [(1.5, 0.0), (0.8, 0.6), (-0.5, -0.4)])
def test_region_prefilter_keeps_every_point_deskewing_brings_in(speed, yaw_rate):
    """perceive culls points before de-skewing them; the points it keeps are exactly those
    that de-skewing everything and then cutting the region of interest keeps."""
    rng = np.random.default_rng(11)
    n = 40000
    pts = np.zeros(n, dtype=vlp16.POINT_DTYPE)
    pts["x"] = rng.uniform(CFG.roi_x_min_m - 1.5, CFG.roi_x_max_m + 1.5, n)
    pts["y"] = rng.uniform(CFG.roi_y_min_m - 1.5, CFG.roi_y_max_m + 1.5, n)
    pts["z"] = rng.uniform(-1.0, 0.5, n)
    pts["time_s"] = np.sort(rng.uniform(0.0, 0.1, n))
    pose = Pose2D(5.0, 0.0, 0.0, 0.0, speed_mps=speed, yaw_rate_radps=yaw_rate)
    res = P.perceive(pts, pose, MOUNT, CFG, scan_stamp_s=4.95)  # dt from -0.05 to +0.05 s
    veh = P.sensor_to_vehicle(P.xyz_of(pts), MOUNT)
    every = P.deskew(veh, 4.95 - 5.0 + pts["time_s"], speed, yaw_rate)
    want = int(np.count_nonzero(P.roi_mask(every, CFG, MOUNT)))
    moved = np.count_nonzero(P.roi_mask(every, CFG, MOUNT) != P.roi_mask(veh, CFG, MOUNT))
    assert moved > 20  # the test means something: de-skewing moves points across the border
    assert res.points_in == want


def test_a_person_standing_in_a_trunk_line_between_two_trees_is_a_person():
    # trees every 2 m on the rows at d = +-2; a person against the left line at s = 7 (within
    # the row band: the scenario keeps obstacles inside the rows), 1 m from the trees at 6
    # and 8
    person = {"kind": "person", "radius_m": 0.25, "height_m": 1.7}
    sc = scenario(obstacles=[], extra=[{"at": [7.0, 1.7], **person}])
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, _ = scan_from(world, 2.0)
    res = P.perceive(pts, pose, MOUNT, CFG, rows)
    people = [o for o in res.obstacles if o.could_be_person]
    assert len(people) == 1
    assert row_coords(rows, people) == pytest.approx(np.array([[7.0, 1.7]]), abs=0.3)
    # the trees themselves stay trunks, every one in view
    members = row_coords(rows, res.row_members)
    assert len(members) >= 8 and np.all(np.abs(np.abs(members[:, 1]) - 2.0) < 0.15)
    assert np.min(np.hypot(members[:, 0] - 7.0, members[:, 1] - 1.7)) > 0.5
    # without the map's trunks the same cluster is taken for a trunk, as before
    bare = P.RowGeometry(rows.origin_x_m, rows.origin_y_m, rows.bearing_deg, rows.width_m)
    res = P.perceive(pts, pose, MOUNT, CFG, bare)
    assert not [o for o in res.obstacles if o.could_be_person]


def test_a_tree_of_another_row_is_no_person_with_the_blocks_trees():
    """A block: the rows beyond the lane's two carry trees that can look a person's size (a
    trunk 0.2 m wide whose cluster spreads past 0.25 m, taller than a crouching adult). The
    lane's rules do not reach them; the block's map does. A person in the lane stays one."""
    person = {"kind": "person", "radius_m": 0.25, "height_m": 1.7}
    sc = scenario(obstacles=[], extra=[{"at": [8.0, 0.5], **person}])
    world = OrchardWorld.from_scenario(sc, neighbour_rows=1)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, _ = scan_from(world, 2.0)
    # people as narrow as a trunk seen from afar (0.18 m): the trees beyond are their size
    cfg = dataclasses.replace(CFG, person_min_width_m=0.18)
    alone = P.perceive(pts, pose, MOUNT, cfg, rows)
    people = row_coords(rows, [o for o in alone.obstacles if o.could_be_person])
    beyond = np.abs(people[:, 1]) > 4.0  # the neighbour rows, at d = +-6
    assert beyond.sum() >= 3  # without the block's trees such trees are taken for people
    trees = np.array([(t.x_m, t.y_m) for t in world.trunks])
    mapped = dataclasses.replace(rows, trees_enu_m=trees)
    res = P.perceive(pts, pose, MOUNT, cfg, mapped)
    people = row_coords(rows, [o for o in res.obstacles if o.could_be_person])
    assert people == pytest.approx(np.array([[8.0, 0.5]]), abs=0.3)
    # the trees stay obstacles (the planner keeps to its lane's), not people
    assert len(res.obstacles) == len(alone.obstacles)


def test_the_rows_of_a_short_lane_fit_with_the_maps_trees():
    """A 7 m lane of trunks 0.28 m thick every 1.8 m: from its middle every trunk is near, its
    top beams stop below 2.2 m and it looks a person's size. Such clusters standing at the
    map's trees are trunks for the row fit; without the map's trees there is no fit."""
    sc = scenario_from_mapping(
        {
            "name": "short lane",
            "planner": "paper_field",
            "row": {"width_m": 3.0},
            "start": [0, 0],
            "goal": [6, 0],
            "obstacles": [],
            "world": {
                "row_origin_enu_m": [5.0, -3.0],
                "row_bearing_deg": 30.0,
                "tree_spacing_m": 1.8,
                "trunk_radius_m": 0.14,
                "row_length_m": 7.0,
            },
        },
        planner_sets=PAPER_SETS,
    )
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose, _ = scan_from(world, 3.0, 0.1)
    bare = dataclasses.replace(rows, trunks=None)
    res = P.perceive(pts, pose, MOUNT, CFG, bare)
    assert res.row_fit is None
    sized = [P.could_be_person(o.height_m, 2.0 * o.radius_m, CFG) for o in res.row_members]
    assert sum(sized) >= 4  # the trunks are a person's size
    res = P.perceive(pts, pose, MOUNT, CFG, rows)
    fit = res.row_fit
    assert fit is not None and fit.trunks_left + fit.trunks_right >= 6
    assert fit.lateral_m == pytest.approx(0.1, abs=0.03)  # the robot's offset from the centre
    assert abs(fit.heading_rad) < math.radians(1.0)


def test_only_a_cluster_beyond_the_lanes_rows_is_taken_for_a_tree_of_the_map():
    """A lane 4 m wide (trunk lines at d = +-2), a neighbour row at d = +6, trees every 2 m."""
    trees_sd = np.array([(s, d) for s in (0.0, 2.0, 4.0) for d in (-2.0, 2.0, 6.0)])
    rows = P.RowGeometry(0.0, 0.0, 0.0, 4.0, trees_enu_m=np.zeros((0, 2)))
    trees = np.column_stack(rows.frame.to_enu(trees_sd[:, 0], trees_sd[:, 1]))
    rows = dataclasses.replace(rows, trees_enu_m=trees)
    at_sd = np.array(
        [
            (2.0, 6.0),  # on a neighbour-row tree: that tree
            (2.0, 5.75),  # 0.25 m from it, beyond the lane's rows: that tree
            (2.0, 6.5),  # 0.5 m from it: not (a person beside the tree stays one)
            (2.0, 1.55),  # 0.45 m from one of the lane's own trees, inside the lane: not
            (2.0, 2.0),  # on a lane tree: the lane's own rules decide, not this one
        ]
    )
    wxy = np.column_stack(rows.frame.to_enu(at_sd[:, 0], at_sd[:, 1]))
    got = P.other_rows_tree(wxy, at_sd[:, 1], rows, CFG)
    assert got.tolist() == [True, True, False, False, False]
    bare = dataclasses.replace(rows, trees_enu_m=None)
    assert not P.other_rows_tree(wxy, at_sd[:, 1], bare, CFG).any()

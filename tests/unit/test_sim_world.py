"""The simulated orchard and LiDAR emitter: geometry, ray casting, packet schedule, fidelity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers import vlp16
from mower_ctl.config.planner import PAPER_SETS
from mower_ctl.config.scenario import scenario_from_mapping
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.world import (
    KIND_CROWN,
    KIND_GROUND,
    KIND_NONE,
    KIND_OBSTACLE,
    KIND_TRUNK,
    OrchardWorld,
    RowFrame,
    Solid,
)
from tests.codecs.test_vlp16_codec import _cross_check
from tests.unit.lidar_reference import (
    random_obstacles,
    reference_cast,
    reference_rays,
    reference_render,
)


def make_world(bearing=0.0, origin=(0.0, 0.0), slope=0.0, obstacles=None) -> OrchardWorld:
    obs = [{"at": [4.0, 0.6]}, {"at": [8.0, -0.8], "shape": "box", "radius_m": 0.3}]
    sc = scenario_from_mapping(
        {
            "name": "w",
            "planner": "paper_field",
            "obstacles": obs if obstacles is None else obstacles,
            "world": {
                "row_bearing_deg": bearing,
                "row_origin_enu_m": list(origin),
                "ground_slope_deg": slope,
            },
        },
        planner_sets=PAPER_SETS,
    )
    return OrchardWorld.from_scenario(sc)


def test_scattered_trunks_leave_the_planned_places_and_nothing_else():
    w = make_world(bearing=30.0, origin=(5.0, -3.0), slope=5.0)
    a, b = w.scattered(0.05, seed=3), w.scattered(0.05, seed=3)
    assert w.scattered(0.0, seed=3) is w
    moved = np.array(
        [(t.s_m - p.s_m, t.d_m - p.d_m) for t, p in zip(a.trunks, w.trunks, strict=True)]
    )
    assert [(t.x_m, t.y_m) for t in a.trunks] == [(t.x_m, t.y_m) for t in b.trunks]  # seeded
    assert [(t.x_m, t.y_m) for t in w.scattered(0.05, seed=4).trunks] != [
        (t.x_m, t.y_m) for t in a.trunks
    ]
    assert np.all(np.abs(moved) > 0) and np.all(np.abs(moved) < 0.05 * 5)
    assert 0.02 < float(np.std(moved)) < 0.08  # 52 draws of 5 cm
    for t in a.trunks:  # the ENU place, the row frame's and the ground under it agree
        s, d = w.frame.from_enu(t.x_m, t.y_m)
        assert (float(s), float(d)) == pytest.approx((t.s_m, t.d_m), abs=1e-9)
        assert t.z0_m == pytest.approx(float(w.ground_height(t.x_m, t.y_m)), abs=1e-9)
        assert t.z1_m - t.z0_m == pytest.approx(2.5)
    assert a.obstacles == w.obstacles


def test_row_frame_conventions():
    north = RowFrame(0.0, 0.0, 0.0, 4.0)
    assert north.us == pytest.approx((0.0, 1.0)) and north.ud == pytest.approx((-1.0, 0.0))
    assert north.yaw_rad == pytest.approx(math.pi / 2)
    east = RowFrame(10.0, 20.0, 90.0, 4.0)
    x, y = east.to_enu(3.0, 1.0)  # 3 m east, 1 m to the left (north)
    assert (float(x), float(y)) == pytest.approx((13.0, 21.0))
    s, d = east.from_enu(x, y)
    assert (float(s), float(d)) == pytest.approx((3.0, 1.0))
    assert east.yaw_rad == pytest.approx(0.0)


def test_trunks_and_obstacles_from_scenario():
    w = make_world(bearing=30.0, origin=(5.0, -3.0))
    trunks = w.trunks
    assert len(trunks) == 2 * 13  # 25 m rows, a trunk every 2 m, both rows
    assert sorted({t.d_m for t in trunks}) == [-2.0, 2.0]
    assert all(t.radius_m == 0.1 and t.z1_m == pytest.approx(2.5) for t in trunks)
    ob = w.obstacles
    assert [(o.s_m, o.d_m, o.box) for o in ob] == [(4.0, 0.6, False), (8.0, -0.8, True)]
    x, y = w.frame.to_enu(4.0, 0.6)
    assert (ob[0].x_m, ob[0].y_m) == pytest.approx((float(x), float(y)))


def test_cast_ground_solids_and_range_limit():
    w = make_world(slope=5.0)
    g = math.tan(math.radians(5.0))
    origins = np.array([[0.0, 10.0, 3.0], [0.0, 0.0, 1.2], [0.0, 0.0, 1.2], [0.0, 0.0, 1.2]])
    dirs = np.array([[0, 0, -1.0], [-0.6, 4.0, 0.0], [0.8, 8.0, 0.0], [0.0, 0.0, 1.0]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rng, kind = w.cast(origins, dirs, 100.0)
    assert kind.tolist() == [KIND_GROUND, KIND_OBSTACLE, KIND_OBSTACLE, KIND_NONE]
    assert rng[0] == pytest.approx(3.0 - 10.0 * g, abs=1e-9)  # ground rises along +s (north)
    assert rng[1] == pytest.approx(math.hypot(-0.6, 4.0) - 0.1, abs=1e-3)  # cylinder r 0.1
    # box of half side 0.3 centred (x=0.8, y=8), standing on the slope from z = 8 g to 8 g + 1:
    # the near face y = 7.7 along the ray's direction
    assert rng[2] == pytest.approx(7.7 / (8.0 / math.hypot(0.8, 8.0)), abs=1e-6)
    assert np.isinf(rng[3])
    # the trunk at (s=0, d=+2) is at ENU (-2, 0): a horizontal ray west hits it at 1.9 m
    r, k = w.cast(np.array([[0.0, 0.0, 1.0]]), np.array([[-1.0, 0.0, 0.0]]))
    assert k[0] == KIND_TRUNK and r[0] == pytest.approx(1.9)
    r, k = w.cast(np.array([[0.0, 0.0, 1.0]]), np.array([[-1.0, 0.0, 0.0]]), max_range_m=1.5)
    assert k[0] == KIND_NONE


def test_emitter_schedule_and_packet_fields():
    w = make_world()
    em = LidarEmitter(w, send=False, start_azimuth_deg=10.0)
    pose = SensorPose(0.0, 0.0, 0.9, yaw_rad=math.pi / 2)
    data = em.render(0.0, 0.1, pose)
    assert len(data) == 76 * 1206  # packets starting in [0, 0.1 s): ceil(75.35)
    assert em.render(0.0, 0.1, pose) == b""  # already rendered
    rec = vlp16.packet_view(vlp16.as_packet_array(data))
    assert set(np.diff(rec["stamp_us"].astype(int)).tolist()) <= {1327, 1328}
    az = rec["blocks"]["azimuth"].astype(int).ravel()
    step = np.diff(az) % 36000
    assert set(step.tolist()) <= {39, 40}  # 0.398 deg per block at 600 rpm
    assert az[0] == 1000 and rec["product_id"][0] == 0x22 and rec["return_mode"][0] == 0x37
    more = em.render(0.1, 0.2, pose)
    assert len(more) == 75 * 1206


def test_emitted_points_lie_on_the_world_surfaces():
    w = make_world(slope=3.0, bearing=20.0, origin=(1.0, 2.0))
    em = LidarEmitter(w, send=False, range_noise_m=0.0)
    x, y = w.frame.to_enu(1.0, 0.2)
    pose = SensorPose(float(x), float(y), 1.0, 0.03, -0.05, w.frame.yaw_rad + 0.1)
    pts = vlp16.decode_packets(em.render(0.0, 0.1, pose))
    assert len(pts) > 10000
    xyz = np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(float)
    enu = xyz @ pose.rotation().T + [pose.x_m, pose.y_m, pose.z_m]
    ground = pts["intensity"] == w.INTENSITY[KIND_GROUND]
    dz = enu[ground, 2] - w.ground_height(enu[ground, 0], enu[ground, 1])
    assert np.abs(dz).max() < 0.003  # 2 mm distance quantization, float32
    ob = w.obstacles[0]
    hit = pts["intensity"] == w.INTENSITY[KIND_OBSTACLE]
    near = hit & (np.hypot(enu[:, 0] - ob.x_m, enu[:, 1] - ob.y_m) < 0.5)
    assert np.count_nonzero(near) > 30
    radial = np.hypot(enu[near, 0] - ob.x_m, enu[near, 1] - ob.y_m)
    assert np.abs(radial - ob.radius_m).max() < 0.003


def test_dual_mode_emits_pairs_that_decode_once():
    w = make_world()
    pose = SensorPose(0.0, 0.0, 0.9)
    single = vlp16.decode_packets(LidarEmitter(w, send=False, range_noise_m=0).render(0, 0.1, pose))
    em = LidarEmitter(w, send=False, range_noise_m=0, return_mode=vlp16.ReturnMode.DUAL)
    data = em.render(0.0, 0.1, pose)
    assert len(data) == 151 * 1206
    dual = vlp16.decode_packets(data)
    assert np.all(dual["return_type"] == vlp16.RETURN_BOTH)
    # the same columns per second (dual: 6 per packet, single: 12)
    assert len(dual) / (151 * 6) == pytest.approx(len(single) / (76 * 12), rel=0.01)


def test_simulated_packets_cross_check_with_velodyne_decoder():
    w = make_world(bearing=45.0)
    data = LidarEmitter(w, send=False).render(0.0, 0.12, SensorPose(0.5, 0.5, 0.9))
    packets = [data[i : i + 1206] for i in range(0, len(data), 1206)]
    assert _cross_check(packets) > 15000


# ---------------------------------------------------------------- fast path against reference

_MOVES = {
    "static": (SensorPose(0.3, 1.0, 0.9, 0.02, -0.05, 1.2), None),
    "moving": (
        SensorPose(0.3, 1.0, 0.9, 0.02, -0.05, 1.2),
        SensorPose(0.35, 1.02, 0.91, 0.025, -0.045, 1.25),
    ),
    "yaw across pi": (
        SensorPose(0.0, 0.5, 0.9, 0.0, 0.04, 3.1),
        SensorPose(0.0, 0.5, 0.9, 0, 0, -3.1),
    ),
    "beside a trunk": (SensorPose(-1.75, 2.0, 0.9, 0.0, 0.0, 0.3), None),  # trunk at (-2, 2)
}


@pytest.mark.parametrize("move", sorted(_MOVES))
@pytest.mark.parametrize("dual", [False, True])
def test_render_matches_the_reference_implementation(move, dual):
    w = make_world(slope=3.0, bearing=20.0, origin=(1.0, 2.0))
    pose, pose_to = _MOVES[move]
    mode = vlp16.ReturnMode.DUAL if dual else vlp16.ReturnMode.STRONGEST
    kw = dict(send=False, return_mode=mode, start_azimuth_deg=33.0, seed=4)
    fast, ref = LidarEmitter(w, **kw), LidarEmitter(w, **kw)
    for t0, t1 in ((0.0, 0.02), (0.02, 0.1), (0.1, 0.23)):  # a step, a revolution and more
        a = fast.render(t0, t1, pose, pose_to)
        b = reference_render(ref, t0, t1, pose, pose_to, brute=True)
        _assert_same_packets(a, b)
    assert fast.next_packet == ref.next_packet


def _assert_same_packets(a: bytes, b: bytes) -> None:
    """Equal but for distances one 2 mm unit apart where a range sits on a rounding edge."""
    pa, pb = vlp16.as_packet_array(a), vlp16.as_packet_array(b)
    assert pa.shape == pb.shape
    ra, rb = vlp16.packet_view(pa), vlp16.packet_view(pb)
    da = ra["blocks"]["returns"]["distance"].astype(int)
    db = rb["blocks"]["returns"]["distance"].astype(int)
    assert np.abs(da - db).max() <= 1 and np.count_nonzero(da != db) <= 2
    same = np.frombuffer(a, np.uint8) == np.frombuffer(b, np.uint8)
    assert np.count_nonzero(~same) <= 4  # the two bytes of at most two distances


@pytest.mark.parametrize("max_range_m", [100.0, 6.0])
@pytest.mark.parametrize("group", [1, 32])
def test_cast_matches_brute_force_for_any_grouping(max_range_m, group):
    w = make_world(slope=-4.0, bearing=75.0, origin=(-2.0, 3.0))
    rng = np.random.default_rng(7)
    n = 32 * 400
    x, y = w.frame.to_enu(rng.uniform(-1, 20, n), rng.uniform(-2.5, 2.5, n))
    o = np.column_stack([x, y, rng.uniform(0.2, 3.0, n)])
    u = rng.normal(size=(n, 3))
    u[: n // 2, 2] *= 0.2  # half of them nearly horizontal, more of them meet trunks
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    got_m, got_kind = w.cast(o, u, max_range_m, ray_group=group)
    ref_m, ref_kind = reference_cast(w, o, u, max_range_m, brute=True)
    assert np.array_equal(got_kind, ref_kind)
    assert {KIND_TRUNK, KIND_OBSTACLE} <= set(got_kind.tolist())
    hit = np.isfinite(ref_m)
    assert np.array_equal(np.isfinite(got_m), hit)
    assert np.abs(got_m[hit] - ref_m[hit]).max() < 1e-9
    box = w.obstacles[1]
    end = o + u * np.where(hit, got_m, 0.0)[:, None]
    on_box = (got_kind == KIND_OBSTACLE) & (
        np.hypot(end[:, 0] - box.x_m, end[:, 1] - box.y_m) < 0.5
    )
    assert box.box and np.count_nonzero(on_box) > 10


@pytest.mark.parametrize("shell_each", [False, True])
def test_cast_level_ground_and_coincident_solids_the_first_listed_wins(shell_each, monkeypatch):
    """Also with every solid its own shell (sim_hw.world._shells): the coincident twins and a
    farther solid listed before them keep the winner they had when tested one after the other."""
    import sim_hw.world as world_mod

    base = make_world()  # level ground: the cast's shortcut for z = 0
    assert base.ground_slope_deg == 0.0
    twin = Solid(3.0, 1.0, 0.3, 0.0, 1.5, KIND_TRUNK)  # then an obstacle in the same place
    solids = [twin, Solid(3.0, 1.0, 0.3, 0.0, 1.5, KIND_OBSTACLE)]
    if shell_each:
        monkeypatch.setattr(world_mod, "SHELL_SOLIDS", 1)
        monkeypatch.setattr(world_mod, "SHELL_GROWTH", 1)
        solids = [Solid(9.0, 3.0, 0.3, 0.0, 1.5, KIND_OBSTACLE), *solids, *base.solids]
    w = OrchardWorld(base.frame, solids)
    _, shells = world_mod._shells(np.arange(len(w.solids), dtype=float))
    assert shells == (len(solids) if shell_each else 1)
    rng = np.random.default_rng(3)
    n = 32 * 100
    o = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 0.8)])
    a = np.arctan2(1.0, 3.0) + rng.uniform(-0.15, 0.15, n)
    e = rng.uniform(-0.3, 0.2, n)
    u = np.column_stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    got_m, got_kind = w.cast(o, u, 100.0, ray_group=32)
    ref_m, ref_kind = reference_cast(w, o, u, 100.0, brute=True)
    assert np.array_equal(got_kind, ref_kind) and np.array_equal(got_m, ref_m)
    assert np.count_nonzero(got_kind == KIND_TRUNK) > 100  # the twins are hit, as a trunk
    assert KIND_OBSTACLE not in got_kind and KIND_GROUND in got_kind
    down = u[:, 2] < -0.05
    assert np.all(got_m[down] <= 0.8 / -u[down, 2] + 1e-9)  # the ground at z = 0, or nearer
    if shell_each:  # a scene of trunks, obstacles, people and crowns in shells of one
        _assert_cast_as_brute_force(_random_scene(4, 20, True), o, u, 32)


def test_emitter_rays_match_the_per_slot_trigonometry():
    w = make_world()
    em = LidarEmitter(w, send=False, start_azimuth_deg=359.9)
    pose, pose_to = _MOVES["moving"]
    idx = em.packet_times(0.0, 0.1)
    az_cd, o_ref, u_ref = reference_rays(em, idx, 0.0, 0.1, pose, pose_to)
    poses = em._packet_poses(idx * em.packet_time_s, 0.0, 0.1, pose, pose_to)
    o, u = em._rays(az_cd, poses)
    assert np.abs(o.T - o_ref).max() < 1e-12 and np.abs(u.T - u_ref).max() < 1e-12


def test_crowns_cast_as_spheroids_match_brute_force_and_hide_what_is_behind():
    """Crowns (sim_hw/orchard.py crown_solids) over the trunks: the cast meets them where an
    independent solution of the spheroid's equation does, for any grouping."""
    from sim_hw.canopy import CanopyParams
    from sim_hw.orchard import crown_solids

    base = make_world(bearing=30.0, slope=3.0)
    crowns = crown_solids(base, CanopyParams())
    w = OrchardWorld(base.frame, [*base.solids, *crowns], base.ground_slope_deg)
    rng = np.random.default_rng(11)
    n = 32 * 300
    x, y = w.frame.to_enu(rng.uniform(0, 20, n), rng.uniform(-1.0, 1.0, n))
    o = np.column_stack([x, y, rng.uniform(0.5, 1.0, n)])
    u = rng.normal(size=(n, 3))
    u[:, 2] = np.abs(u[:, 2])  # upwards: into the crowns
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for group in (1, 32):
        got_m, got_kind = w.cast(o, u, 100.0, ray_group=group)
        ref_m, ref_kind = reference_cast(w, o, u, 100.0, brute=True)
        assert np.array_equal(got_kind, ref_kind)
        hit = np.isfinite(ref_m)
        assert np.abs(got_m[hit] - ref_m[hit]).max() < 1e-9
    assert np.count_nonzero(got_kind == KIND_CROWN) > n // 4
    # a crown's point lies on the surface of one of them: (dx^2 + dy^2) / R^2 + (dz / H)^2 = 1
    end = o + u * np.where(hit, got_m, 0.0)[:, None]
    c = CanopyParams()
    on = got_kind == KIND_CROWN
    cx, cy, gz = (np.array([getattr(t, a) for t in crowns]) for a in ("x_m", "y_m", "z0_m"))
    zc = gz - c.crown_base_m + 0.5 * (c.crown_base_m + c.crown_top_m)  # z0_m is the base
    hh = 0.5 * (c.crown_top_m - c.crown_base_m)
    f = ((end[on, 0:1] - cx) ** 2 + (end[on, 1:2] - cy) ** 2) / c.crown_radius_m**2
    f += ((end[on, 2:3] - zc) / hh) ** 2
    assert np.abs(f - 1.0).min(axis=1).max() < 1e-6


# ---------------------------------------------------------------- random scenes against brute force


def _random_scene(seed: int, n_obstacles: int, crowns: bool) -> OrchardWorld:
    """Trunks on a random slope and bearing, ``n_obstacles`` random cylinders, boxes and
    people in and beside the lane, and the canopy's crowns over the trunks when asked."""
    from sim_hw.canopy import CanopyParams
    from sim_hw.orchard import crown_solids

    rng = np.random.default_rng(seed)
    base = make_world(
        bearing=float(rng.uniform(0, 360)),
        origin=(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5))),
        slope=float(rng.uniform(-4, 4)),
        obstacles=[],
    )
    solids = [*base.solids, *random_obstacles(base, n_obstacles, rng, (-2, 27), (-2.5, 2.5))]
    if crowns:
        solids += crown_solids(base, CanopyParams())
    return OrchardWorld(base.frame, solids, base.ground_slope_deg)


def _assert_cast_as_brute_force(w: OrchardWorld, o: np.ndarray, u: np.ndarray, group: int):
    got_m, got_kind = w.cast(o, u, 100.0, ray_group=group)
    ref_m, ref_kind = reference_cast(w, o, u, 100.0, brute=True)
    assert np.array_equal(got_kind, ref_kind)
    hit = np.isfinite(ref_m)
    assert np.array_equal(np.isfinite(got_m), hit)
    assert np.abs(got_m[hit] - ref_m[hit]).max() < 1e-9
    return got_kind


@pytest.mark.parametrize("crowns", [False, True])
@pytest.mark.parametrize("n_obstacles", [6, 150])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_cast_of_random_scenes_matches_brute_force(seed, n_obstacles, crowns):
    """Random scenes of trunks, objects, people and crowns on a slope, with many solids (cast
    in shells) and few: the VLP-16's own rays of a moving sensor, and random rays in groups."""
    w = _random_scene(seed, n_obstacles, crowns)
    rng = np.random.default_rng(100 + seed)
    em = LidarEmitter(w, send=False, start_azimuth_deg=float(rng.uniform(0, 360)))
    s0 = float(rng.uniform(0, 20))
    x, y = w.frame.to_enu(s0, float(rng.uniform(-0.8, 0.8)))
    z = float(w.ground_height(x, y)) + 0.9
    yaw = w.frame.yaw_rad + float(rng.uniform(-0.3, 0.3))
    pose = SensorPose(float(x), float(y), z, 0.02, -0.03, yaw)
    pose_to = SensorPose(float(x) + 0.01, float(y) + 0.005, z, 0.021, -0.029, yaw + 0.01)
    idx = em.packet_times(0.0, 0.1)  # a revolution
    poses = em._packet_poses(idx * em.packet_time_s, 0.0, 0.1, pose, pose_to)
    t_blk = (idx * em.packet_time_s)[:, None] + em._block_t[None, :]
    cd = np.mod(np.rint(np.mod(em.start_azimuth_deg + em.rpm * 6.0 * t_blk, 360.0) * 100), 36000)
    o, u = em._rays(cd.astype(np.int64), poses)
    kinds = _assert_cast_as_brute_force(w, o.T, u.T, 32)
    assert {KIND_GROUND, KIND_TRUNK, KIND_OBSTACLE} <= set(kinds.tolist())
    if crowns:
        assert KIND_CROWN in kinds
    n = 32 * 150
    xs, ys = w.frame.to_enu(rng.uniform(-1, 26, n), rng.uniform(-2.5, 2.5, n))
    o = np.column_stack([xs, ys, rng.uniform(0.1, 4.0, n)])
    u = rng.normal(size=(n, 3))
    u[: n // 2, 2] *= 0.2
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    _assert_cast_as_brute_force(w, o, u, 32)
    _assert_cast_as_brute_force(w, o, u, 1)


def test_render_with_a_walking_person_and_many_obstacles_matches_the_reference():
    """The world changes every step (a person walks along the lane, as SimOrchard._walk moves
    it) among enough obstacles to be cast in shells: the packets are the reference's."""
    from sim_hw.world import KIND_PERSON

    w0 = _random_scene(7, 120, crowns=False)
    person = Solid(0.0, 0.0, 0.25, 0.0, 1.7, KIND_PERSON)
    kw = dict(send=False, start_azimuth_deg=12.0, seed=9)
    fast, ref = LidarEmitter(w0, **kw), LidarEmitter(w0, **kw)
    x, y = w0.frame.to_enu(3.0, 0.0)
    z = float(w0.ground_height(x, y)) + 0.9
    pose = SensorPose(float(x), float(y), z, 0.0, 0.01, w0.frame.yaw_rad)
    seen = 0
    for k in range(6):
        px, py = w0.frame.to_enu(5.0 + 0.05 * k, 0.2)
        pz = float(w0.ground_height(px, py))
        walker = Solid(float(px), float(py), person.radius_m, pz, pz + 1.7, KIND_PERSON)
        w = OrchardWorld(w0.frame, [*w0.solids, walker], w0.ground_slope_deg)
        fast.world = ref.world = w
        t0, t1 = 0.02 * k, 0.02 * (k + 1)
        a = fast.render(t0, t1, pose)
        b = reference_render(ref, t0, t1, pose, brute=True)
        _assert_same_packets(a, b)
        pts = vlp16.decode_packets(a)
        seen += np.count_nonzero(pts["intensity"] == w.INTENSITY[KIND_PERSON])
    assert seen > 0

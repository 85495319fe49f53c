"""The simulator's truth: contacts of the real footprint and the minimum clearance."""

import math
import tracemalloc

import numpy as np
import pytest

from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, DEFAULT_RIG, DEFAULT_SCENARIO, on_bus, sim_config
from sim_hw.columns import CHUNK_ROWS
from sim_hw.orchard import SimOrchard
from sim_hw.rig import load_rig
from sim_hw.world import KIND_OBSTACLE


def make_orchard(tmp_path, faults=()) -> SimOrchard:
    sc = load_scenario(DEFAULT_SCENARIO)  # paper field 1: obstacles at (4, 0.6), (8, -0.8) ...
    cfg = sim_config(load_config(DEFAULT_CONFIG), sc, tmp_path / "devices.json")
    return SimOrchard(
        sc,
        on_bus(load_rig(DEFAULT_RIG), cfg),
        lidar_target=("127.0.0.1", 9),
        device_file=tmp_path / "devices.json",
        faults=faults,
    )


@pytest.fixture
def orchard(tmp_path):
    o = make_orchard(tmp_path)
    yield o
    o.close()


def outline_distance(fp, px: float, py: float, x: float, y: float, yaw: float) -> float:
    """The brute-force reference: point (px, py) to the footprint rectangle at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = c * (px - x) + s * (py - y), -s * (px - x) + c * (py - y)
    ex = max(lx - fp.front_m, -fp.rear_m - lx, 0.0)
    ey = max(abs(ly) - fp.half_width_m, 0.0)
    return math.hypot(ex, ey)


def test_contacts_are_counted_once_each_and_the_clearance_is_the_exact_minimum(orchard):
    o, fp = orchard, orchard.footprint
    # a pass along the row at d = 0, then onto the first obstacle twice, with a turn
    poses = [(s, 0.0, 0.0) for s in np.arange(0.0, 3.0, 0.25)]
    poses += [(3.5, 0.35, 0.3), (3.55, 0.4, 0.3), (2.0, 0.0, 0.0), (3.45, 0.3, 1.2)]
    poses += [(2.0, 1.75, 0.0)]  # sideways into the trunk at s = 2 of the left row
    obstacles = [s for s in o.world.solids if s.kind == KIND_OBSTACLE]
    clearance, want = [], []
    for k, (s, d, yaw) in enumerate(poses):
        x, y = o.frame.to_enu(s, d)
        o.vehicle.x_m, o.vehicle.y_m = float(x), float(y)
        o.vehicle.yaw_rad = o.frame.yaw_rad + yaw
        o._record(0.1 * k)
        clearance.append(o.truth.min_clearance_m)
        # by brute force: every obstacle against the exact outline, the minimum so far
        here = min(
            outline_distance(fp, b.x_m, b.y_m, o.vehicle.x_m, o.vehicle.y_m, o.vehicle.yaw_rad)
            - b.radius_m
            for b in obstacles
        )
        want.append(min(want[-1], here) if want else here)
    hits = o.truth.collisions
    assert [(c["s_m"], c["d_m"], c["kind"]) for c in hits] == [(4.0, 0.6, "obstacle")] * 2 + [
        (2.0, 2.0, "trunk")
    ]
    assert [c["t_s"] for c in hits] == [1.2, 1.5, 1.6]  # entered, stayed, left, entered again
    assert clearance == pytest.approx(want, abs=1e-12)
    assert want[0] > 3.0 and want[-1] < 0.0


def test_the_truth_costs_32_bytes_a_step_and_keeps_every_step(orchard):
    """An hour at 50 Hz is 180,000 steps: as lists of tuples of floats that was about 290
    bytes a step (52 MB an hour); the columns hold 32 (5.8 MB), plus one chunk."""
    o = orchard
    o._record(0.0)  # the first chunk exists before the count starts
    steps = 20_000
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(1, steps + 1):
        o.vehicle.x_m, o.vehicle.y_m = 0.01 * k, 0.001 * (k % 7)
        o._record(0.02 * k)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown / steps <= 32 + 32 * CHUNK_ROWS / steps  # 32 bytes a row, one chunk ahead
    tr = o.truth
    n = steps + 2  # the constructor's first record, the one above, and the loop's
    assert len(tr.track) == n and tr.sd.shape == (n, 2) and len(tr.t_s) == n
    assert tr.t_s[-1] == pytest.approx(0.02 * steps)
    s, d = o.frame.from_enu(0.01 * steps, 0.001 * (steps % 7))
    assert tr.sd[-1] == pytest.approx([float(s), float(d)], abs=1e-12)
    xy = np.array(o.frame.to_enu(*tr.sd.T))
    assert tr.path_length_m == pytest.approx(float(np.hypot(*np.diff(xy, axis=1)).sum()))


def test_the_person_fault_steps_out_of_the_robots_way_then_is_gone(tmp_path):
    """The person appears 2 m ahead; when the fault ends they walk square to the robot's
    heading (to its left when straight ahead) at PERSON_WALK_MPS, and after PERSON_LEAVE_S
    they are gone: they never vanish where they stood."""
    from sim_hw.orchard import PERSON_AHEAD_M, PERSON_LEAVE_S, PERSON_WALK_MPS, Fault

    o = make_orchard(tmp_path, (Fault("person", 1.0, 2.0),))
    try:
        v = o.vehicle
        heading = np.array([math.cos(v.yaw_rad), math.sin(v.yaw_rad)])
        left = np.array([-heading[1], heading[0]])
        o._apply_faults(1.0)
        start = np.array([o._person.x_m, o._person.y_m])
        assert np.allclose(start, (v.x_m, v.y_m) + PERSON_AHEAD_M * heading)
        assert any(s is o._person for s in o.world.solids)
        o._apply_faults(2.5)  # still standing there
        assert np.allclose((o._person.x_m, o._person.y_m), start)
        o._apply_faults(3.0)  # the fault ends: they start to walk
        assert o.person_history[-1][1] == 3.0
        o._apply_faults(4.0)
        moved = np.array([o._person.x_m, o._person.y_m]) - start
        assert moved @ left == pytest.approx(PERSON_WALK_MPS * 1.0)
        assert moved @ heading == pytest.approx(0.0, abs=1e-9)
        z0 = o.base_world.ground_height(o._person.x_m, o._person.y_m)
        assert o._person.z0_m == pytest.approx(z0)
        o._apply_faults(3.0 + PERSON_LEAVE_S)
        assert o._person is None and len(o.world.solids) == len(o.base_world.solids)
    finally:
        o.close()


def test_a_walking_person_walks_under_the_crowns_and_the_crowns_stand(tmp_path):
    """The crowns the LiDAR sees come after the scenario's obstacles among the world's
    solids: the walker's index must still be the walker's (it once moved a crown)."""
    import dataclasses

    from mower_base.scenario import ObstacleSpec
    from sim_hw.world import KIND_CROWN, KIND_PERSON

    sc = load_scenario(DEFAULT_SCENARIO)
    walker = ObstacleSpec(
        at=(20.0, -1.0), radius_m=0.25, height_m=1.7, kind="person", walk_mps=-0.8
    )
    sc = dataclasses.replace(sc, obstacles=(walker,), canopy={"seed": 1, "lidar_sees_crowns": True})
    cfg = sim_config(load_config(DEFAULT_CONFIG), sc, tmp_path / "devices.json")
    o = SimOrchard(
        sc, on_bus(load_rig(DEFAULT_RIG), cfg), lidar_target=("127.0.0.1", 9),
        device_file=tmp_path / "devices.json",
    )  # fmt: skip
    try:
        crowns = [(c.x_m, c.y_m, c.z0_m) for c in o.base_world.solids if c.kind == KIND_CROWN]
        assert crowns
        o._walk(5.0)
        people = [p for p in o.world.solids if p.kind == KIND_PERSON]
        assert len(people) == 1
        s, d = o.frame.from_enu(people[0].x_m, people[0].y_m)
        assert (float(s), float(d)) == pytest.approx((20.0 - 0.8 * 5.0, -1.0), abs=1e-9)
        assert [(c.x_m, c.y_m, c.z0_m) for c in o.world.solids if c.kind == KIND_CROWN] == crowns
    finally:
        o.close()

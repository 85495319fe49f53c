"""Lockstep system tests of issue 14's safety items: a LiDAR that cannot see, and people.

Through the real drivers against sim_hw, as the other system tests. Each of these failed on
main before the fix: the blind LiDAR runs ended in a collision with no stop, and a person
present at the start was planned around at 0.28 m with the blade on.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from mower_base.scenario import ObstacleSpec, paper_scenario_path
from mower_ctl.config import load_scenario
from mower_ctl.sim import SimRun, public
from sim_hw.orchard import PERSON_RADIUS_M, Fault
from tests.system.test_sim_controller import CFG, speed_at

pytestmark = pytest.mark.timeout(300)
SAFETY = CFG.safety


def scenario(obstacles=None, people=()):
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    base = sc.obstacles if obstacles is None else tuple(obstacles)
    persons = tuple(
        ObstacleSpec(at=p, radius_m=PERSON_RADIUS_M, height_m=1.7, kind="person") for p in people
    )
    return dataclasses.replace(sc, obstacles=(*base, *persons))


def sim(sc, faults=(), duration_s=None):
    r = SimRun(sc, CFG, faults=tuple(Fault.parse(f) for f in faults), duration_s=duration_s)
    return r, public(r.run())


# the controller judges the blade radius from its fused pose and the last scan's person
# (10 Hz, the robot moves 5 cm a scan): at the radius itself truth and belief may differ
BLADE_EDGE_M = 0.1


def blade_on_near(r, person_xy_of_t, radius_m):
    """Ticks where the blade was commanded on with the true person's surface within
    ``radius_m - BLADE_EDGE_M`` of the vehicle's reference point (truth at the same time)."""
    truth = r.orchard.truth
    sd = truth.sd
    xs, ys = r.orchard.frame.to_enu(sd[:, 0], sd[:, 1])
    where = {round(float(t), 6): (x, y) for t, x, y in zip(truth.t_s, xs, ys, strict=True)}
    bad = []
    for t, _state, blade, _v, _rpm in r.trace:
        p = person_xy_of_t(t)
        if p is None or not blade:
            continue
        x, y = where[round(t, 6)]
        if math.hypot(x - p[0], y - p[1]) - PERSON_RADIUS_M <= radius_m - BLADE_EDGE_M:
            bad.append(round(t, 2))
    return bad


def static_person(r, s_d):
    x, y = r.orchard.frame.to_enu(*s_d)
    return lambda _t: (float(x), float(y))


# ---------------------------------------------------------------- a LiDAR that cannot see


def test_lidar_blind_fault_stops_within_the_lidar_timeout():
    # packets keep coming at the full rate, every return zero (a covered or failed laser)
    r, s = sim(scenario(), faults=["lidar-blind@10"], duration_s=14)
    stop = s["stops"][0]
    assert stop["reason"] == "lidar_blind"
    assert 10.0 < stop["t_s"] <= 10.0 + SAFETY.lidar_timeout_s + 0.2
    assert speed_at(r, 13.5) == pytest.approx(0.0, abs=0.01)
    assert s["blind_scans"] >= 30  # every scan after 10 s: 10 Hz
    assert r.devices.lidar.counters["scans"] >= 130  # they did come, fresh
    assert s["collisions"] == []


def test_scans_whose_returns_the_receiver_drops_are_no_scans():
    # what `lidar: {min_range_m: 120}` did (check-config refuses that now): every return is
    # filtered out, the scans come fresh and empty. Here the receiver's limit changes at 10 s.
    r = SimRun(scenario(), CFG, duration_s=14)
    tick = r.ctl.loop.tick

    def tick_then_blind(now):
        if now >= 10.0:
            r.devices.lidar.min_range_m = 120.0
        tick(now)

    r.ctl.loop.tick = tick_then_blind
    s = public(r.run())
    stop = s["stops"][0]
    assert stop["reason"] == "lidar_blind"
    assert 10.0 < stop["t_s"] <= 10.0 + SAFETY.lidar_timeout_s + 0.2
    assert speed_at(r, 13.5) == pytest.approx(0.0, abs=0.01)
    assert s["collisions"] == []


def test_a_blind_lidar_at_the_start_never_lets_the_robot_move():
    r, s = sim(scenario(), faults=["lidar-blind@0"], duration_s=15)  # 10 s waiting for READY
    assert s["final_state"] == "INIT"
    assert s["path_length_m"] < 0.01
    assert max(row[3] for row in r.trace) < 0.01


# ---------------------------------------------------------------- people


def test_a_person_ahead_at_the_start_stops_the_robot_and_it_goes_on_after():
    # --fault person@0.5: 2 m ahead while the robot waits to start (the 0.28 m pass)
    r, s = sim(scenario(), faults=["person@0.5"], duration_s=70)
    assert s["min_person_clearance_m"] >= SAFETY.person_clearance_m
    assert s["stops"][0]["reason"] == "person_ahead"
    assert speed_at(r, 8.0) == pytest.approx(0.0, abs=0.01)  # waits while the person stands
    assert speed_at(r, 16.0) > 0.2  # the person left at 10.5 s
    assert s["success"], s
    appeared, left, x, y = r.orchard.person_history[0]
    assert (appeared, left) == pytest.approx((0.5, 10.5), abs=0.03)
    # one who appears is seen in the next whole revolution (<= 0.2 s) and perceived in it
    seen = appeared + 0.25
    assert not blade_on_near(
        r, lambda t: (x, y) if seen <= t < left else None, SAFETY.blade_danger_radius_m
    )


def test_a_person_beside_the_path_is_passed_with_the_clearance_and_the_blade_off():
    # standing 0.6 m beside the lane centre, from t = 0, in an empty lane
    at = (8.0, 0.6)
    r, s = sim(scenario(obstacles=(), people=[at]), duration_s=70)
    assert s["success"], s
    assert s["collisions"] == []
    assert s["min_person_clearance_m"] >= SAFETY.person_clearance_m
    assert not blade_on_near(r, static_person(r, at), SAFETY.blade_danger_radius_m)
    assert any(row[2] for row in r.trace)  # it did mow away from the person


def test_a_person_among_the_obstacles_from_the_start():
    at = (10.0, -1.0)  # between the paper field's obstacles at s = 8 and 12
    r, s = sim(scenario(people=[at]), duration_s=70)
    assert s["success"], s
    assert s["collisions"] == []
    assert s["min_person_clearance_m"] >= SAFETY.person_clearance_m
    assert s["min_clearance_m"] > 0.1
    assert not blade_on_near(r, static_person(r, at), SAFETY.blade_danger_radius_m)


def test_where_the_lane_leaves_no_room_the_robot_stops_and_waits():
    # a person in the lane centre: passing at 1 m would put the robot in the trees
    at = (7.0, 0.0)
    r, s = sim(scenario(obstacles=(), people=[at]), duration_s=40)
    assert s["final_state"] == "PAUSED"
    assert [st["reason"] for st in s["stops"]] == ["person_ahead"]
    assert s["min_person_clearance_m"] >= SAFETY.person_clearance_m
    assert speed_at(r, 39.0) == pytest.approx(0.0, abs=0.01)
    assert s["collisions"] == [] and s["row_crossings"] == 0
    assert not blade_on_near(r, static_person(r, at), SAFETY.blade_danger_radius_m)


# ---------------------------------------------------------------- what the LiDAR cannot see


def test_a_low_box_that_drops_below_the_lowest_beam_is_not_forgotten():
    # a 0.3 m box on the path, 2.9 m out: the lowest beam (0.9 m up, 15 degrees down) sees its
    # top only beyond about 2.2 m from the sensor. The GNSS drops out as the robot starts, so
    # it stands still in front of the box for longer than the memory's 4 s, the box unseen
    # all the while; the run failed on the memory's time-only rule (campaign seed 1, orchard
    # 17): it drove on into the box it had forgotten.
    box = ObstacleSpec(at=(2.9, 0.0), radius_m=0.18, height_m=0.3, shape="box")
    r, s = sim(scenario([box]), faults=["gnss-loss@1.5+8"])
    assert [st["reason"] for st in s["stops"]][:1] == ["gnss_lost"]
    assert s["collisions"] == [] and s["success"]
    assert s["min_clearance_m"] > 0.1
    assert r.ctl.sight.memory.held(s["sim_time_s"]) == 0  # nothing held once past it

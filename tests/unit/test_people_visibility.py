"""The proof that a scan sees, people near the path, and what the supervisor does with both."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drivers.vlp16 import beam_table
from mower_base.messages import Scan
from mower_ctl.config.control import SafetyConfig
from mower_ctl.config.lidar import MountPose, PerceptionConfig
from mower_ctl.obstacles import ObstacleMemory
from mower_ctl.people import check_people, path_stretch
from mower_ctl.perception import could_be_person
from mower_ctl.safety import State
from mower_ctl.visibility import MIN_PROOF_RINGS, proof_rings, scan_visibility
from tests.unit.test_loop_control_safety import inputs, running_supervisor

VLP16 = tuple(sorted(float(e) for e in beam_table("VLP16").elevation_deg))
MOUNT = MountPose()  # 0.9 m up, level
PCFG = PerceptionConfig()
SAFETY = SafetyConfig()


def scan(share_by_ring, firings=100, elevations=VLP16):
    returns = np.array([int(round(s * firings)) for s in share_by_ring])
    return Scan(
        stamp_s=0.0,
        points=np.zeros(0),
        packets=firings // 24 + 1,
        firings_per_ring=firings,
        ring_returns=returns,
        ring_elevation_deg=elevations,
    )


# ---------------------------------------------------------------- visibility


def test_the_proof_rings_are_the_lower_rings_that_meet_the_ground_near_by():
    rings = proof_rings(VLP16, MOUNT, 0.3, 12.0)
    # 0.9 m up: -15 deg meets the ground 3.5 m away ... -5 deg 10.3 m; -3 deg is 17 m away
    assert [VLP16[i] for i in rings] == [-15.0, -13.0, -11.0, -9.0, -7.0, -5.0]
    for i in rings:
        assert 0.3 <= MOUNT.z_m / math.sin(math.radians(-VLP16[i])) <= 12.0
    # a receiver that drops every return closer than 120 m can prove nothing
    assert len(proof_rings(VLP16, MOUNT, 120.0, 12.0)) == 0
    # a mount tilted 8 deg: a ring must reach the ground at its shallowest azimuth
    tilted = dataclasses.replace(MOUNT, pitch_deg=8.0)
    assert [VLP16[i] for i in proof_rings(VLP16, tilted, 0.3, 12.0)] == [-15.0, -13.0]


def test_a_scan_sees_only_when_its_proof_rings_returned():
    all_back = [1.0] * 8 + [0.0] * 8  # the upper half sees the open sky: nothing returns
    v = scan_visibility(scan(all_back), MOUNT, 0.3, PCFG)
    assert v.sees and v.proof_rings == 6 and v.share == pytest.approx(1.0)
    half = PCFG.min_ground_return_share
    almost = scan([half - 0.05] * 16)
    assert not scan_visibility(almost, MOUNT, 0.3, PCFG).sees
    assert scan_visibility(scan([half + 0.05] * 16), MOUNT, 0.3, PCFG).sees
    # a covered laser: every firing, no return
    v = scan_visibility(scan([0.0] * 16), MOUNT, 0.3, PCFG)
    assert not v.sees and v.share == 0.0 and "ground returns 0 %" in v.reason
    # returns from the upper rings (canopy) do not prove the ground is seen
    assert not scan_visibility(scan([0.0] * 8 + [1.0] * 8), MOUNT, 0.3, PCFG).sees


def test_a_scan_without_ring_statistics_or_proof_rings_never_sees():
    bare = Scan(stamp_s=0.0, points=np.zeros(0), packets=76)
    assert scan_visibility(bare, MOUNT, 0.3, PCFG).reason == "no ring statistics"
    v = scan_visibility(scan([1.0] * 16), MOUNT, 120.0, PCFG)
    assert not v.sees and v.proof_rings < MIN_PROOF_RINGS


# ---------------------------------------------------------------- people


def test_person_bounds():
    assert could_be_person(1.7, 0.5, PCFG)  # an adult
    assert could_be_person(1.0, 0.3, PCFG)  # a child, or a crouching adult seen side on
    assert not could_be_person(1.0, 0.2, PCFG)  # the paper's 0.2 m posts
    assert not could_be_person(0.5, 0.5, PCFG)  # a crate
    assert not could_be_person(2.5, 0.5, PCFG)  # taller than anyone: a tree, a pole
    assert not could_be_person(1.7, 2.0, PCFG)  # a wall


def test_path_stretch_cuts_and_extends():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    cut = path_stretch(p, 1.5)
    assert cut[-1].tolist() == pytest.approx([1.0, 0.5])
    assert np.hypot(*np.diff(cut, axis=0).T).sum() == pytest.approx(1.5)
    longer = path_stretch(p, 5.0)
    assert longer[-1].tolist() == pytest.approx([1.0, 4.0])  # straight on
    assert path_stretch(None, 3.0).tolist() == [[0.0, 0.0], [3.0, 0.0]]


def test_people_ahead_and_near_the_blade():
    hw = 0.35
    reach = hw + SAFETY.person_clearance_m
    one = np.array([0.25])
    # straight ahead, 2 m: both
    c = check_people(np.array([[2.0, 0.0]]), one, None, SAFETY, hw)
    assert c.ahead and c.near_blade and c.nearest_m == pytest.approx(1.75)
    # beside the path, just out of the clearance band: not ahead, but within the blade radius
    c = check_people(np.array([[2.0, reach + 0.25 + 0.01]]), one, None, SAFETY, hw)
    assert not c.ahead and c.near_blade
    c = check_people(np.array([[2.0, reach + 0.25 - 0.01]]), one, None, SAFETY, hw)
    assert c.ahead
    # beyond the stop distance: neither; the blade only within its danger radius
    far = SAFETY.person_stop_distance_m + hw + 1.3
    c = check_people(np.array([[far, 0.0]]), one, None, SAFETY, hw)
    assert not c.ahead and not c.near_blade
    # behind the robot: it moves away
    assert not check_people(np.array([[-1.0, 0.3]]), one, None, SAFETY, hw).ahead
    # the planned path bends away from someone straight ahead...
    away = np.array([[0.0, 0.0], [1.0, 0.8], [2.0, 2.0], [3.0, 3.5]])
    assert not check_people(np.array([[2.5, -1.0]]), one, away, SAFETY, hw).ahead
    # ...or toward someone beside
    assert check_people(np.array([[2.0, 2.0]]), one, away, SAFETY, hw).ahead
    assert check_people(np.zeros((0, 2)), np.zeros(0), None, SAFETY, hw) == check_people(
        np.zeros((0, 2)), np.zeros(0), away, SAFETY, hw
    )


def test_the_memory_keeps_a_person_marked_and_forgets_who_left():
    m = ObstacleMemory()
    m.update(np.array([[5.0, 0.0], [8.0, 1.0]]), np.array([0.25, 0.1]), 0.0, np.array([1, 0]))
    # the same person, seen as a smaller cluster (partly hidden): still a person
    m.update(np.array([[5.05, 0.0]]), np.array([0.1]), 0.1, np.array([False]))
    assert m.persons(0.1, 1.0).tolist() == [True, False]
    assert m.persons(1.2, 1.0).tolist() == [False, False]  # not seen for 1.1 s: gone
    assert len(m.arrays()[0]) == 2  # while the memory still plans around both


# ---------------------------------------------------------------- the supervisor


def test_a_person_ahead_pauses_and_one_near_the_blade_stops_the_blade():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, person_near_blade=True))
    assert d.state is State.RUNNING and not d.blade_on and d.speed_scale == 1.0
    d = sup.update(inputs(1.1))
    assert d.blade_on
    d = sup.update(inputs(1.2, person_ahead=True, person_near_blade=True))
    assert d.state is State.PAUSED and d.reasons == ("person_ahead",) and not d.blade_on
    assert sup.update(inputs(2.0)).state is State.PAUSED
    assert sup.update(inputs(2.0 + SAFETY.resume_delay_s + 0.01)).state is State.RUNNING


def test_scans_that_come_but_cannot_see_are_named():
    sup = running_supervisor()
    d = sup.update(inputs(5.0, lidar_last_s=4.0, lidar_blind_last_s=4.95))
    assert d.state is State.PAUSED and d.reasons == ("lidar_blind",)
    sup = running_supervisor()  # blind long ago, then silent: stale
    d = sup.update(inputs(5.0, lidar_last_s=4.0, lidar_blind_last_s=4.1))
    assert d.reasons == ("lidar_stale",)


def test_a_flooded_lidar_link_pauses():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, lidar_flooded=True))
    assert d.state is State.PAUSED and d.reasons == ("lidar_flooded",) and not d.blade_on


def test_after_a_gap_in_sight_what_reappears_close_is_no_intruder():
    # an obstacle 1.5 m ahead drops out of sight (a flood, a blind spell) and comes back:
    # without forgetting, it would be an intruder for as long as it stands there
    from mower_ctl.safety import IntrusionMonitor

    mon = IntrusionMonitor(SAFETY)
    post = (5.0, 0.6)
    for _ in range(SAFETY.intrusion_history_scans + 1):
        assert not mon.update([post], [(1.5, 0.6)])
    for _ in range(3):
        mon.update([], [])
    assert mon.update([post], [(1.5, 0.6)])  # back, not known any more: taken for one
    mon.forget()
    for _ in range(SAFETY.intrusion_history_scans + 5):
        assert not mon.update([post], [(1.5, 0.6)])

"""Lockstep system tests of bad input from the devices (issue 14): through the real drivers.

A LiDAR link flooded from the sensor's own address (every packet ten times): the receiver's
poll is bounded and the supervisor stops on the flood, then the row is completed.

A receiver that claims RTK fixed with fields no receiver can mean: before the codec's limits,
the 1e12 m altitude moved the fix 668 km through the ECEF step, the filter re-initialized
there after its reset time and the robot believed its row done 4 m from the start.
"""

from __future__ import annotations

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_scenario
from mower_ctl.sim import SimRun, public
from sim_hw.orchard import Fault
from tests.system.test_sim_controller import CFG, CRUISE, speed_at

pytestmark = pytest.mark.timeout(300)


def test_implausible_gnss_fields_never_reach_the_fusion():
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    # longer than fusion.gnss_reset_after_s: the fixes would have become the pose
    assert CFG.fusion.gnss_reset_after_s < 5.0
    r = SimRun(sc, CFG, faults=(Fault.parse("gnss-implausible@8+5"),))
    s = public(r.run())
    assert s["success"], s
    assert s["max_deviation_m"] <= 0.15
    assert r.ctl.ekf.last_reset_s is None  # the pose was never re-initialized
    assert all(st["reason"] in ("gnss_lost", "mission_complete") for st in s["stops"])
    rejects = r.devices.gnss.health().counters
    # 5 s at 10 Hz: every GGA (altitude) and RMC/VTG (speed) of the fault refused, by name
    assert rejects["reject_implausible_altitude"] >= 49
    assert rejects["reject_implausible_speed"] >= 98
    # no fix used meanwhile: slow, then stopped after gnss_no_fix_stop_s, on again after
    assert speed_at(r, 10.0) <= CFG.safety.degraded_speed_scale * CRUISE + 0.03
    assert speed_at(r, 12.5) == pytest.approx(0.0, abs=0.01)
    assert speed_at(r, 17.0) > 0.3


def test_a_flooded_lidar_link_stops_the_robot_until_it_clears():
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, CFG, faults=(Fault.parse("lidar-flood@8+4"),), duration_s=70)
    s = public(r.run())
    assert s["success"], s
    stop = s["stops"][0]
    assert stop["reason"].startswith("lidar_flooded")
    assert 8.0 < stop["t_s"] <= 8.0 + 0.2
    assert speed_at(r, 11.5) == pytest.approx(0.0, abs=0.01)
    # the flood ended at 12 s; running again once the backlog drained and the link cleared
    resumed = next(t for t, state, *_ in r.trace if t > 12.0 and state == "RUNNING")
    assert resumed < 12.0 + 4.0
    c = r.devices.lidar.counters
    cap = CFG.lidar.max_datagrams_per_poll
    assert c["flood_onsets"] >= 1
    assert c["polls_at_cap"] + c["polls_at_budget"] >= 10
    # 4 s of ten copies of about 754 packets a second arrived, but no poll held them all:
    assert c["datagrams"] <= r.ctl.loop.task("sense").stats.runs * cap
    assert s["collisions"] == []

"""Paper field 1 under a canopy (issue 20), lockstep through the real drivers: the simulated
receiver is RTK float between the crowns the whole lane (sim_hw/canopy.py), and the lane's
trunk rows fitted in each scan (mower_ctl/rowfit.py) hold the fused pose in the lane, so the
robot mows it at full speed with the blade on; without the rows' fit it believes the float."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_base.scenario import ObstacleSpec, paper_scenario_path
from mower_ctl.config import load_scenario
from sim_hw.world import KIND_PERSON
from tests.system.test_sim_controller import CFG, NO_LANE_HOLD, SimRun

pytestmark = pytest.mark.timeout(300)
CANOPY = {"seed": 11}


def canopy_run(cfg, change=lambda sc: sc, duration_s=None):
    base = load_scenario(paper_scenario_path("paper_field_1"))
    sc = change(dataclasses.replace(base, canopy=CANOPY))
    r = SimRun(sc, cfg, duration_s=duration_s)
    poses = []
    r.ctl.add_frame_sink("poses", lambda f: poses.append(f.localized.pose))
    s = r.run()
    tr, frame = r.orchard.truth, r.orchard.frame
    err = []
    for p in poses:
        if math.isfinite(p.sigma_xy_m):
            i = int(np.argmin(np.abs(tr.t_s - p.stamp_s)))
            s_m, d_m = frame.from_enu(p.x_m, p.y_m)
            err.append((s_m - tr.sd[i, 0], d_m - tr.sd[i, 1]))
    err = np.array(err)
    return r, s, err[:, 1], err[:, 0]


def out_of_the_scans(sc):
    """The crowns for the receiver only (the LiDAR's scene without them)."""
    return dataclasses.replace(sc, canopy={**CANOPY, "lidar_sees_crowns": False})


def test_under_the_canopy_the_rows_hold_the_lane_and_the_robot_mows_it():
    r, s, lateral, along = canopy_run(CFG, out_of_the_scans)
    fix = s["fix_time_s"]
    assert fix.get("rtk_float", 0.0) > 0.9 * sum(fix.values())  # float between the crowns
    assert s["success"], s["reason"]
    assert s["collisions"] == [] and s["row_crossings"] == 0
    # along the row the trunks matched to the site's regular rows hold the position
    print(f"along max {np.abs(along).max():.3f} rms {math.sqrt(float(np.mean(along**2))):.3f}")
    assert float(np.abs(along).max()) < 0.05
    assert abs(s["final_sd_m"][0] - 20.0) <= 0.3
    assert float(np.abs(lateral).max()) < 0.05 and math.sqrt(float(np.mean(lateral**2))) < 0.02
    running = [row for row in r.trace if row[1] == "RUNNING"]
    assert sum(1 for row in running if row[2]) > 0.95 * len(running)  # the blade mowed
    ekf = r.ctl.localizer.ekf.counters
    assert ekf["rows_accepted"] > 300 and ekf.get("gnss_reset", 0) == 0
    assert ekf["rows_along_accepted"] > 300


def test_with_the_crowns_in_the_scans_the_lane_is_mowed_and_the_rows_still_fitted():
    """The LiDAR sees the crowns too (lidar_sees_crowns): their undersides over the lane
    reach down to their base (1.2 m). What hangs over free space is dropped
    (perception.overhanging); what is left at perception.overhead_m (1.1 m) or higher,
    square to the fitted ground, passes over the vehicle: it makes no
    obstacle and no safety zone counts it (overhead.reach_up). Before the overhead height
    this run paused twice, the blade on 64 % of the running time (docs/canopy.md)."""

    def seen(sc):
        return dataclasses.replace(sc, canopy={**CANOPY, "lidar_sees_crowns": True})

    r, s, lateral, along = canopy_run(CFG, seen)
    assert s["success"], s["reason"]
    assert s["collisions"] == [] and s["row_crossings"] == 0
    assert [x["reason"] for x in s["stops"]] == ["mission_complete"]  # no pause on the way
    _, out, _, _ = canopy_run(CFG, out_of_the_scans)
    assert s["sim_time_s"] <= out["sim_time_s"] + 1.0  # as fast as with the crowns out
    assert float(np.abs(lateral).max()) < 0.05 and float(np.abs(along).max()) < 0.05
    running = [row for row in r.trace if row[1] == "RUNNING"]
    blade = sum(1 for row in running if row[2]) / len(running)
    print(f"blade on {100 * blade:.0f} % of the running time")
    assert blade > 0.95
    assert r.ctl.localizer.ekf.counters["rows_accepted"] > 300


def test_without_the_lane_hold_float_slows_the_robot_and_stops_the_blade():
    # Float from the start, so every second of the lane shows it: the first 30 s (the whole
    # lane at half speed is over 65 s; 41 s under RTK fixed)
    r, s, _, _ = canopy_run(NO_LANE_HOLD, duration_s=30.0)
    assert s["collisions"] == [] and s["row_crossings"] == 0
    running = [row for row in r.trace if row[1] == "RUNNING"]
    assert len(running) > 20 * 50  # it ran for most of the 30 s
    assert sum(1 for row in running if row[2]) < 0.1 * len(running)
    # at the degraded speed, not cruise (the median: the odd fixed epoch between crowns
    # lets it speed up for a moment); 2 s after it started, past the drives' ramp
    cruising = sorted(row[3] for row in running[100:])
    median = cruising[len(cruising) // 2]
    assert 0.1 < median <= CFG.safety.degraded_speed_scale * CFG.control.cruise_mps + 0.03


def hard_lane(sc):
    """Paper field 1's lane with what the row fit must not be pulled by: four missing trees
    in a row on the left (s = 8..14 m) and two on the right (s = 18, 20 m), a post standing
    in the left trunk line inside that gap, a box in the right trunk line between two trees,
    a person standing in the left trunk line and another walking it towards the robot from
    the row's end at 0.8 m/s (the scenario keeps each object's surface inside the rows:
    their centres are within 0.26 m of the trunk line, inside the fit's gate). The people are
    narrow enough to be trunks, but possible people, so never trunks."""
    world = dataclasses.replace(sc.world, missing_left=(4, 5, 6, 7), missing_right=(9, 10))
    extra = (
        ObstacleSpec(at=(11.0, 1.91), radius_m=0.08, height_m=1.2),  # a post in the gap
        ObstacleSpec(at=(15.0, -1.84), radius_m=0.15, height_m=0.8, shape="box"),
        ObstacleSpec(at=(17.0, 1.74), radius_m=0.25, height_m=1.7, kind="person"),
        ObstacleSpec(
            at=(24.0, -1.74), radius_m=0.25, height_m=1.7, kind="person", walk_mps=-0.8
        ),  # fmt: skip
    )
    return dataclasses.replace(sc, world=world, obstacles=sc.obstacles + extra)


def test_missing_trees_things_in_the_trunk_lines_and_a_walking_person_pull_nothing():
    r, s, lateral, along = canopy_run(CFG, hard_lane)
    print(f"lateral max {np.abs(lateral).max():.3f} m, along max {np.abs(along).max():.3f} m,"
          f" closest to a person {s['min_person_clearance_m']:.2f} m")  # fmt: skip
    assert s["success"], s["reason"]
    assert s["collisions"] == [] and s["row_crossings"] == 0
    # a person was passed within 2 m (the one standing at s = 17 m as well as the walker);
    # the walker walked: under the crowns its place once moved a crown instead
    assert s["min_person_clearance_m"] < 2.0
    walker = [o for o in r.orchard.world.solids if o.kind == KIND_PERSON and o.d_m < 0]
    assert len(walker) == 1 and walker[0].s_m < 24.0 - 0.8 * 0.5 * s["sim_time_s"]
    assert float(np.abs(lateral).max()) < 0.05 and float(np.abs(along).max()) < 0.05
    ekf = r.ctl.localizer.ekf.counters
    assert ekf["rows_accepted"] > 300 and ekf["rows_along_accepted"] > 300

"""The missions' test block under a canopy (issue 20), lockstep through the real drivers.

The simulated receiver is RTK float or worse nearly everywhere (the block's lanes are 6 m
long and its headland 2.3 m deep: the crowns hide the sky there too). The lanes' trunk rows,
fitted in every scan and matched to the map's trees, hold the fused pose, so the robot mows
its lanes with the blade on; the turns run slowed with the blade off (below RTK fixed and no
rows to hold). The edge lane's outer passes see the next lanes' rows beside the near one:
they must not take the fit (they did: the blade stayed off on those passes).

The LiDAR sees the crowns too. Their undersides come down to 1.2 m over the headland's
turns. Before perception.overhead_m, with the crowns' base then at 1.0 m, the robot stood
PAUSED on obstacle_stop_zone in a turn from 66.5 s to the end of its run, coverage 24.6 %
(docs/canopy.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mower_ctl.config import load_config, load_scenario
from mower_ctl.mission.geomap import load_map
from mower_ctl.mission.plan import plan_mission
from mower_ctl.mission_sim import BlockRun
from mower_ctl.sim import DEFAULT_CONFIG, public
from tests.datafiles import data_file

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(900), pytest.mark.xdist_group(__name__)]
CANOPY = {"seed": 7, "lidar_sees_crowns": True}  # crowns over the lanes, in the scans too


@pytest.fixture(scope="module")
def block_under_canopy(tmp_path_factory):
    cfg_file = tmp_path_factory.mktemp("canopy-block") / "sim-block.yaml"
    cfg_file.write_text(
        Path(DEFAULT_CONFIG).read_text(encoding="utf-8") + "mission:\n  cut_width_m: 0.8\n",
        encoding="utf-8",
    )
    cfg = load_config(cfg_file)
    plan = plan_mission(
        load_map(data_file("maps", "test_block.geojson")), cfg.mission, cfg.drives.track_width_m
    )
    obstacles = load_scenario(data_file("maps", "test_block_obstacle.yaml")).obstacles
    run = BlockRun(plan, cfg, obstacles, canopy=CANOPY)
    ticks = []  # (on a pass, RUNNING, blade on, pose error in m)
    frame, truth = run.orchard.frame, run.orchard.truth

    def sink(f):
        if f.localized is None or f.guarded is None:
            return
        p, d = f.localized.pose, f.guarded.decision
        if not math.isfinite(p.sigma_xy_m):
            return
        ticks.append((not run.navigator.turning, d.state.name == "RUNNING", d.blade_on,
                      p.stamp_s, p.x_m, p.y_m))  # fmt: skip

    run.ctl.add_frame_sink("canopy-test", sink)
    s = public(run.run())
    t_true = truth.t_s
    xy_true = np.column_stack(frame.to_enu(truth.sd[:, 0], truth.sd[:, 1]))
    rows = []
    for on_pass, running, blade, t, x, y in ticks:
        i = int(np.argmin(np.abs(t_true - t)))
        rows.append((on_pass, running, blade, math.hypot(x - xy_true[i, 0], y - xy_true[i, 1])))
    return s, np.array(rows, dtype=float), run.ctl.localizer.ekf.counters


def test_the_block_under_the_canopy_is_mowed_without_collision_or_fence_violation(
    block_under_canopy,
):
    s, _, _ = block_under_canopy
    fix = s["fix_time_s"]
    assert fix.get("rtk_fixed", 0.0) < 0.05 * sum(fix.values())  # the canopy's, nearly all
    assert s["success"], s["reason"]
    assert s["passes_driven"] == s["passes_planned"] == 9 and s["passes_repeated"] == 0
    assert s["collisions"] == [] and s["fence_violations"] == 0
    assert s["coverage_fraction"] >= 0.88  # 97 % in open sky: the lanes' ends lose the fit


def test_in_the_lanes_the_blade_mows_and_the_pose_is_the_trunks(block_under_canopy):
    _, rows, counters = block_under_canopy
    on_pass, running, blade, err = rows.T
    lane = (on_pass > 0) & (running > 0)
    mowing = lane & (blade > 0)
    print(f"blade on {np.count_nonzero(mowing) / np.count_nonzero(lane):.3f} of the lanes' ticks;"
          f" pose error while mowing: max {err[mowing].max():.3f} m,"
          f" RMS {math.sqrt(float(np.mean(err[mowing] ** 2))):.3f} m")  # fmt: skip
    assert np.count_nonzero(mowing) > 0.7 * np.count_nonzero(lane)
    assert float(err[mowing].max()) < 0.08  # lateral and along: rows and trunks hold both
    assert counters["rows_accepted"] > 500 and counters["rows_along_accepted"] > 500


def test_a_turn_below_rtk_fixed_and_unheld_stops_at_its_bound(tmp_path):
    """The same block with ``safety.unheld_drive_max_m`` at 1 m: the first turn (under the
    crowns, float, no lane's rows) stops about 1 m in, with the reason named, and stands:
    RTK fixed does not come back there. (At the default 20 m the block above is done; its
    longest such stretch is a turn's 3.5 m.)"""
    import dataclasses

    base = load_config(DEFAULT_CONFIG)
    cfg_file = tmp_path / "sim-block.yaml"
    cfg_file.write_text(
        Path(DEFAULT_CONFIG).read_text(encoding="utf-8") + "mission:\n  cut_width_m: 0.8\n",
        encoding="utf-8",
    )
    cfg = load_config(cfg_file)
    cfg = dataclasses.replace(cfg, safety=dataclasses.replace(base.safety, unheld_drive_max_m=1.0))
    plan = plan_mission(
        load_map(data_file("maps", "test_block.geojson")), cfg.mission, cfg.drives.track_width_m
    )
    run = BlockRun(plan, cfg, canopy=CANOPY, duration_s=50.0)
    turning, where = [], []

    def sink(f):
        if f.guarded is None or f.localized is None:
            return
        d = f.guarded.decision
        turning.append((f.t_s, run.navigator.turning, d.state.name, [r.value for r in d.reasons]))
        where.append((f.localized.pose.x_m, f.localized.pose.y_m))

    run.ctl.add_frame_sink("bound-test", sink)
    s = public(run.run())
    first_turn = next(k for k, (_, turn, _, _) in enumerate(turning) if turn)
    stop = next(k for k, (_, _, _, why) in enumerate(turning) if "unheld_too_far" in why)
    assert stop > first_turn and all(turning[k][1] for k in range(first_turn, len(turning)))
    xy = np.array(where[first_turn : stop + 1])
    driven_m = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    assert 1.0 <= driven_m <= 1.1  # the bound, and one tick's travel past it
    after = turning[stop:]
    assert all(state != "RUNNING" for _, _, state, _ in after)  # it stands to the end
    assert after[-1][0] - turning[stop][0] > 20.0 and s["passes_driven"] == 1
    assert [x["reason"] for x in s["stops"]][-1] == "unheld_too_far"

"""A miscalibrated controller, lockstep on paper field 1: the simulated robot (its rig,
sim_hw/rig.py) differs from what the controller's configuration believes, and each test shows
what the controller makes of it.

- the wheels 3% larger than the controller's radius: the pose filter estimates the odometry
  scale (1/1.03) and the row is completed as before;
- the LiDAR yawed 1 degree: every obstacle is seen turned by 1 degree about the sensor (its
  lateral error grows by tan(1 deg) a metre ahead), fixed as the robot comes close; completed;
- the antenna 5 cm left of the controller's lever arm: the robot mows a line 5 cm right of the
  one it believes it is on, and sees the obstacles shifted with it; completed.

Nothing here is tuned: the controller runs on config/sim.yaml, only the rig changes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, DEFAULT_RIG, DEFAULT_SCENARIO, SimRun, public
from sim_hw.rig import Rig, load_rig

pytestmark = pytest.mark.timeout(300)
CFG = load_config(DEFAULT_CONFIG)  # what the controller believes: the nominal robot
RIG = load_rig(DEFAULT_RIG)  # the simulated robot, nominal with the blade of config/sim.yaml
SC = load_scenario(DEFAULT_SCENARIO)  # paper field 1
TRUE_OBSTACLES = np.array([o.at for o in SC.obstacles])
SAMPLE_S = 0.1
r = dataclasses.replace


class SampledRun(SimRun):
    """A lockstep run that samples, every 0.1 s of simulated time, the true and the believed
    pose and the obstacles the controller remembers (all in the row frame)."""

    def __init__(self, rig: Rig, cfg=None):
        super().__init__(SC, CFG if cfg is None else cfg, rig=rig)
        self.poses: list[tuple[float, float, float, float, float]] = []  # t, s, d, fs, fd
        self.seen: list[tuple[float, float, float]] = []  # fused s, obstacle s, obstacle d
        self._next_s = 0.0

    def _advance(self, dt_s: float) -> None:
        super()._advance(dt_s)
        now, pose = self.clock.now(), self.ctl.pose
        if now < self._next_s or pose is None or not math.isfinite(pose.sigma_xy_m):
            return
        self._next_s = now + SAMPLE_S - 1e-9
        s, d, _ = self.orchard.true_row_pose()
        fs, fd = self.ctl.rows.to_row(pose.x_m, pose.y_m)
        self.poses.append((now, s, d, fs, fd))
        seen = self.ctl.frame.seen  # the last tick's: what the controller remembers
        if seen is not None:
            self.seen += [(fs, float(os_), float(od)) for os_, od in seen.obstacles_sd]

    def believed_minus_true(self, after_s: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
        """Fused minus true position (s, d) at each sample after ``after_s``."""
        t, s, d, fs, fd = np.array(self.poses).T
        keep = t >= after_s
        return (fs - s)[keep], (fd - d)[keep]

    def obstacle_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """For each remembered obstacle within 0.35 m of a true one: how far ahead of the
        LiDAR it was (m) and its lateral error (believed d minus true d)."""
        fs, os_, od = np.array(self.seen).T
        gaps = np.hypot(os_[:, None] - TRUE_OBSTACLES[:, 0], od[:, None] - TRUE_OBSTACLES[:, 1])
        k = gaps.argmin(axis=1)
        near = gaps[np.arange(len(k)), k] < 0.35
        ahead = os_[near] - fs[near] - CFG.lidar.mount.x_m
        return ahead, od[near] - TRUE_OBSTACLES[k[near], 1]


def completed(run: SampledRun) -> dict:
    s = public(run.run())
    assert s["success"], s
    assert s["collisions"] == [] and s["row_crossings"] == 0
    assert [st["reason"] for st in s["stops"]] == ["mission_complete"] and not s["drive_faults"]
    return s


NO_ROW_FIT = r(CFG, perception=r(CFG.perception, row_fit=r(CFG.perception.row_fit, enabled=False)))


def test_wheels_3_percent_larger_the_filter_estimates_the_odometry_scale():
    true_radius = 1.03 * CFG.drives.wheel.radius_m
    run = SampledRun(r(RIG, drives=r(RIG.drives, wheel=r(RIG.drives.wheel, radius_m=true_radius))))
    s = completed(run)
    # odometry reads 1/1.03 of the true speed; the EKF's scale state k (k v = v_odo) finds it
    assert s["odo_scale"] == pytest.approx(1 / 1.03, abs=0.003)
    ds, dd = run.believed_minus_true()
    assert np.hypot(ds, dd).max() < 0.05  # RTK keeps the pose: the scale is not a drift
    assert s["max_deviation_m"] <= 0.15


def test_lidar_yawed_1_degree_turns_what_it_sees_and_the_row_is_still_completed():
    """Without the lane's rows fitted (as GNSS alone): the yawed sensor's trunk rows would
    give the fused heading the sensor's 1 degree once a fit passes the filter's gate at the
    standing start, where the heading is still loose. Whether one does hangs on small
    differences in the first fits: before perception.overhead_m none did, after it the fit
    of the fifth scan does (below)."""
    yawed = r(RIG, lidar=r(RIG.lidar, mount=r(RIG.lidar.mount, yaw_deg=1.0)))
    run = SampledRun(yawed, NO_ROW_FIT)
    s = completed(run)
    ahead, err_d = run.obstacle_errors()
    # turned 1 degree counter-clockwise, the sensor puts each obstacle 1 degree clockwise of
    # where it is: to the right by tan(1 deg) per metre ahead of the LiDAR
    slope = np.polyfit(ahead, err_d, 1)[0]
    assert slope == pytest.approx(-math.tan(math.radians(1.0)), rel=0.2)
    far = (ahead > 11.0) & (ahead < 15.0)
    assert -0.3 < err_d[far].mean() < -0.15  # 20-25 cm off when first seen
    close = (ahead > -1.0) & (ahead < 1.0)
    # next to it, the error is all but gone: within 3.4 m a view in part does not move what
    # was seen whole away from the robot (obstacles.py), so an obstacle left of the robot
    # keeps the part of its error that points away (1.6 cm on this run; under 1 cm when
    # every view was smoothed in)
    assert abs(err_d[close].mean()) < 0.02
    assert s["odo_scale"] == pytest.approx(1.0, abs=0.003)
    assert s["min_clearance_m"] > 0.3  # the controller planned around what it saw up close


def test_lidar_yawed_1_degree_with_the_row_fit_the_row_is_completed_clear_of_everything():
    """With the rows fitted the fused heading may take the sensor's yaw (the rows are
    straight in its frame): what it sees and where it drives then agree, and the row is
    mowed clear of every obstacle either way."""
    run = SampledRun(r(RIG, lidar=r(RIG.lidar, mount=r(RIG.lidar.mount, yaw_deg=1.0))))
    s = completed(run)
    assert s["min_clearance_m"] > 0.3
    ahead, err_d = run.obstacle_errors()
    close = (ahead > -1.0) & (ahead < 1.0)
    assert abs(err_d[close].mean()) < 0.05


def test_antenna_5_cm_off_the_robot_mows_a_line_5_cm_beside_the_one_it_believes():
    """Without the lane's rows fitted (perception.row_fit.enabled: false), as GNSS alone."""
    true_antenna = r(RIG.gnss.antenna, lever_arm_y_m=CFG.gnss.lever_arm_y_m + 0.05)
    run = SampledRun(r(RIG, gnss=r(RIG.gnss, antenna=true_antenna)), NO_ROW_FIT)
    s = completed(run)
    ds, dd = run.believed_minus_true()
    # the antenna is 5 cm left of where the controller thinks: it believes itself 5 cm left
    assert dd.mean() == pytest.approx(0.05, abs=0.005)
    assert abs(ds.mean()) < 0.03
    assert s["final_sd_m"][1] == pytest.approx(-0.05, abs=0.02)  # truly 5 cm right of d = 0
    # the obstacles, seen from the robot, shift with it: a consistent map 5 cm to the left
    ahead, err_d = run.obstacle_errors()
    close = (ahead > -1.0) & (ahead < 3.0)
    assert err_d[close].mean() == pytest.approx(0.05, abs=0.01)
    assert s["min_clearance_m"] > 0.3


def test_antenna_5_cm_off_under_rtk_fixed_the_fixes_decide_and_the_rows_say_so_only_if_believed():
    """An antenna 5 cm off its configured place, under RTK fixed. The row fit (the default)
    weighs as its new trunks (fusion.rows_reuse_max) beside ten 1.5 cm fixes a second: the
    fixes decide, and the belief keeps the antenna's offset, as without the rows (an offset
    the filter cannot tell from a lane offset of its own: measure the lever arm, docs/deploy.md). A
    filter told that each fit is independent (rows_reuse_max 1) believes the repeated fits
    and meets the truth nearer the rows: less than half the 5 cm is left."""
    true_antenna = r(RIG.gnss.antenna, lever_arm_y_m=CFG.gnss.lever_arm_y_m + 0.05)
    rig = r(RIG, gnss=r(RIG.gnss, antenna=true_antenna))
    run = SampledRun(rig)
    completed(run)
    _, dd = run.believed_minus_true()
    assert dd.mean() == pytest.approx(0.05, abs=0.01)
    independent = r(CFG, fusion=r(CFG.fusion, rows_reuse_max=1.0))
    run = SampledRun(rig, independent)
    completed(run)
    _, dd = run.believed_minus_true()
    assert 0.0 < dd.mean() < 0.025

"""The supervisor's lane hold (issue 20): below RTK fixed a recent, good row fit keeps full
speed and the blade while a fix is in use; a stale or poor fit, or no fix at all, does not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_base.messages import FixQuality, Pose2D
from mower_ctl.config.control import SafetyConfig
from mower_ctl.frame import Localized
from mower_ctl.guard import lane_held
from tests.unit.test_loop_control_safety import inputs, running_supervisor

CFG = SafetyConfig()
FLOAT = int(FixQuality.RTK_FLOAT)


def localized(rows_used_s, sigma_m=0.01) -> Localized:
    pose = Pose2D(0.0, 0.0, 0.0, 0.0)
    return Localized(pose, None, None, None, None, (0.0, 0.0), None, rows_used_s,
                     sigma_m if rows_used_s is not None else math.inf)  # fmt: skip


@pytest.mark.parametrize(
    "used_s, sigma_m, held",
    [
        (None, 0.01, False),  # never a fit
        (10.0, 0.01, True),  # fresh and good
        (10.0 - CFG.lane_hold_fit_age_s - 0.01, 0.01, False),  # stale: the lane's end
        (10.0, CFG.lane_hold_lateral_sigma_m * 1.5, False),  # too few or scattered trunks
    ],
)
def test_the_lane_is_held_by_a_recent_good_fit_only(used_s, sigma_m, held):
    assert lane_held(10.0, localized(used_s, sigma_m), CFG) is held


def test_under_float_a_held_lane_keeps_speed_and_blade_and_a_lost_hold_degrades():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, gnss_quality=FLOAT, lane_held=True, pose_sigma_across_m=0.02))
    assert d.speed_scale == 1.0 and d.blade_on
    d = sup.update(inputs(1.02, gnss_quality=FLOAT, lane_held=False))  # the fit went stale
    assert d.speed_scale == pytest.approx(CFG.degraded_speed_scale) and not d.blade_on


def test_in_a_held_lane_the_pose_is_judged_across_its_rows():
    """Under float the pose's sigma along the row is the float's (about 0.28 m once its
    correlation is counted), above safety.max_sigma_xy_m; in a held lane the supervisor judges
    the sigma across the lane's rows: it mows on while that is small, pauses on
    pose_uncertain when it is not, and judges the largest sigma again once the hold is lost
    or no fix is in use."""
    from mower_ctl.safety import Reason

    along = CFG.max_sigma_xy_m + 0.03
    sup = running_supervisor()
    d = sup.update(inputs(1.0, gnss_quality=FLOAT, lane_held=True, pose_sigma_xy_m=along,
                          pose_sigma_across_m=0.02))  # fmt: skip
    assert d.speed_scale == 1.0 and d.blade_on and Reason.POSE_UNCERTAIN not in d.reasons
    d = sup.update(inputs(1.02, gnss_quality=FLOAT, lane_held=True, pose_sigma_xy_m=along,
                          pose_sigma_across_m=along))  # fmt: skip
    assert Reason.POSE_UNCERTAIN in d.reasons and d.speed_scale == 0.0 and not d.blade_on
    # no hold, no fix, a single or DGPS fix (metres along the row), a turn: the largest sigma
    single, dgps = int(FixQuality.SINGLE), int(FixQuality.DGPS)
    for held, quality, turning in ((False, FLOAT, False), (True, 0, False), (True, single, False),
                                   (True, dgps, False), (True, FLOAT, True)):  # fmt: skip
        sup = running_supervisor()
        d = sup.update(inputs(1.0, gnss_quality=quality, lane_held=held, pose_sigma_xy_m=along,
                              pose_sigma_across_m=0.02, turning=turning))  # fmt: skip
        assert Reason.POSE_UNCERTAIN in d.reasons and d.speed_scale == 0.0, (held, quality)
    sup = running_supervisor()  # a sigma that is not a number is no sigma
    d = sup.update(inputs(1.0, gnss_quality=FLOAT, lane_held=True, pose_sigma_across_m=math.nan))
    assert Reason.POSE_UNCERTAIN in d.reasons


def test_the_pose_stage_gives_the_sigma_across_the_rows_of_the_fit_it_took():
    """Localizer: no fit taken, no sigma across (infinite); once a fit is taken, the filter's
    position sigma across that fit's rows, as the guard passes it to the supervisor."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.frame import Drained
    from mower_ctl.fusion import PoseEkf
    from mower_ctl.localize import Localizer
    from mower_ctl.rowfit import RowFit, RowMeasurement
    from tests.unit.test_fusion import DATUM, ROW

    ekf = PoseEkf(DATUM)
    loc = Localizer(ekf, ROW)
    first = Drained(gnss=(GnssHeading(0.0, ROW.bearing_deg),
                          GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], FLOAT)))  # fmt: skip
    assert loc.update(first, 0.0).sigma_across_rows_m == math.inf
    s0, d0 = ROW.to_row(0.0, 0.0)
    fit = RowFit(d0, 0.0, np.diag([0.02**2, math.radians(0.3) ** 2]), 10, 10, 0.02, 20.0)
    got = loc.update(Drained(), 0.1, rows=RowMeasurement(fit, ROW, 0.1))
    assert got.rows_used_s == 0.1
    assert got.sigma_across_rows_m == pytest.approx(ekf.sigma_across_m(ROW.bearing_deg))
    assert got.sigma_across_rows_m < 0.03 < got.pose.sigma_xy_m  # the float's along the row


def test_a_held_lane_without_any_fix_slows_and_stops_as_before():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, gnss_quality=0, gnss_last_used_s=0.9, lane_held=True))
    assert d.speed_scale == pytest.approx(CFG.degraded_speed_scale) and not d.blade_on
    late = 0.9 + CFG.gnss_no_fix_stop_s + 0.1
    d = sup.update(inputs(late, gnss_quality=0, gnss_last_used_s=0.9, lane_held=True))
    assert "gnss_lost" in [r.value for r in d.reasons] and d.speed_scale == 0.0


def test_driven_too_far_neither_fixed_nor_held_stops_until_either_returns():
    """A block's turn under the canopy: below RTK fixed with no lane to hold, the robot drives
    on slowed for at most safety.unheld_drive_max_m, then stands until RTK fixed or a held
    lane returns. Standing adds nothing; RTK fixed, a held lane or a pass starts the count
    again, and on a pass nothing is counted (the lane hold's rules apply there)."""
    from mower_ctl.safety import Reason, State

    limit = CFG.unheld_drive_max_m
    sup, t, step_m = running_supervisor(), 1.0, 0.01

    def tick(**kw):
        nonlocal t
        t += 0.02
        kw.setdefault("turning", True)
        return sup.update(inputs(t, gnss_quality=FLOAT, **kw))

    for _ in range(int(0.5 * limit / step_m)):
        d = tick(travelled_m=step_m)
    assert d.state is State.RUNNING and sup.unheld_m == pytest.approx(0.5 * limit)
    d = tick(travelled_m=step_m, lane_held=True, pose_sigma_across_m=0.02)  # held: from 0
    assert sup.unheld_m == 0.0 and d.speed_scale == 1.0
    for _ in range(int(2 * limit / step_m)):  # on a pass, unheld: slowed, never counted
        d = tick(travelled_m=step_m, turning=False)
    assert d.state is State.RUNNING and sup.unheld_m == 0.0
    assert d.speed_scale == pytest.approx(CFG.degraded_speed_scale)
    for _ in range(int(limit / step_m) - 1):
        d = tick(travelled_m=step_m)
    assert d.state is State.RUNNING and Reason.UNHELD_TOO_FAR not in d.reasons
    d = tick(travelled_m=2 * step_m)
    assert d.state is State.PAUSED and Reason.UNHELD_TOO_FAR in d.reasons
    assert d.speed_scale == 0.0 and not d.blade_on
    held_at = sup.unheld_m
    for _ in range(3 * int(CFG.resume_delay_s / 0.02)):  # paused: the float's wander of a
        d = tick(travelled_m=step_m, standing=True)  # standing pose is no travel
    assert d.state is State.PAUSED and d.reasons == (Reason.UNHELD_TOO_FAR,)
    assert sup.unheld_m == held_at
    for _ in range(2 + int(CFG.resume_delay_s / 0.02)):  # RTK fixed back (open sky)
        t += 0.02
        d = sup.update(inputs(t, gnss_quality=int(FixQuality.RTK_FIXED), turning=True))
    assert d.state is State.RUNNING and sup.unheld_m == 0.0


def test_an_operators_stop_ends_the_unheld_spell_and_a_start_drives_on():
    """Paused at the bound in a headland where neither RTK fixed nor a lane's rows come back:
    an operator's stop (or abort) takes the robot to IDLE, and a start is accepted and drives
    the turn on with the bound counted anew (it was refused: the pause outlived the stop)."""
    from mower_ctl.safety import Reason, State

    sup, t = running_supervisor(), 1.0
    limit = CFG.unheld_drive_max_m

    def tick(moved_m, standing=False):
        nonlocal t
        t += 0.02
        return sup.update(
            inputs(t, gnss_quality=FLOAT, turning=True, travelled_m=moved_m, standing=standing)
        )

    d = tick(limit + 0.1)
    assert d.state is State.PAUSED and Reason.UNHELD_TOO_FAR in d.reasons
    assert sup.command("stop")[0]
    for _ in range(5):
        d = tick(0.0, standing=True)
    assert d.state is State.IDLE and Reason.UNHELD_TOO_FAR not in d.reasons
    assert sup.command("start")[0]
    for _ in range(3):
        d = tick(0.01)
    assert d.state is State.RUNNING and sup.unheld_m == pytest.approx(0.02)


def test_the_guard_counts_the_pose_s_travel_and_no_jump():
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.geo import RowFrame
    from mower_ctl.guard import Guard

    g = Guard(Config(), RowFrame.from_world(World()))
    assert g._travelled_m(Pose2D(0.0, 1.0, 2.0, 0.0)) == 0.0  # the first pose
    assert g._travelled_m(Pose2D(0.02, 1.03, 2.04, 0.0)) == pytest.approx(0.05)
    reset = Pose2D(0.04, 1.53, 2.04, 0.0, reset_count=1)  # a 0.5 m reset: no travel
    assert g._travelled_m(reset) == 0.0
    assert g._travelled_m(Pose2D(0.06, 1.55, 2.04, 0.0, reset_count=1)) == pytest.approx(0.02)
    assert g._travelled_m(Pose2D(0.08, math.nan, math.nan, 0.0, reset_count=1)) == 0.0
    assert g._travelled_m(Pose2D(0.1, 1.6, 2.04, 0.0, reset_count=1)) == 0.0  # after none


def test_a_fault_reset_ends_the_unheld_spell_and_a_start_while_paused_says_the_way_out():
    """A fault latched while paused at the bound, then reset by an operator: IDLE, and a start
    is accepted (it was refused, and stop and resume too: only an abort got out). While
    paused at the bound a start says how to drive on."""
    from mower_ctl.safety import Reason, State

    sup, t = running_supervisor(), 1.0

    def tick(**kw):
        nonlocal t
        t += 0.02
        base = dict(gnss_quality=FLOAT, turning=True, travelled_m=0.0, standing=True)
        return sup.update(inputs(t, **(base | kw)))

    d = tick(travelled_m=CFG.unheld_drive_max_m + 0.1, standing=False)
    assert d.state is State.PAUSED and Reason.UNHELD_TOO_FAR in d.reasons
    ok, why = sup.command("start")
    assert not ok and "a stop, then a start" in why
    assert tick(drive_faults=("drive node 1: fault",)).state is State.FAULT
    assert sup.reset() and sup.unheld_m == 0.0
    d = tick()
    assert d.state is State.IDLE and Reason.UNHELD_TOO_FAR not in d.reasons
    assert sup.command("start")[0]

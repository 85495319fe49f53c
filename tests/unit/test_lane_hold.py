"""The supervisor's lane hold (issue 20): below RTK fixed a recent, good row fit keeps full
speed and the blade while a fix is in use; a stale or poor fit, or no fix at all, does not."""

from __future__ import annotations

import math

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
    d = sup.update(inputs(1.0, gnss_quality=FLOAT, lane_held=True))
    assert d.speed_scale == 1.0 and d.blade_on
    d = sup.update(inputs(1.02, gnss_quality=FLOAT, lane_held=False))  # the fit went stale
    assert d.speed_scale == pytest.approx(CFG.degraded_speed_scale) and not d.blade_on


def test_a_held_lane_without_any_fix_slows_and_stops_as_before():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, gnss_quality=0, gnss_last_used_s=0.9, lane_held=True))
    assert d.speed_scale == pytest.approx(CFG.degraded_speed_scale) and not d.blade_on
    late = 0.9 + CFG.gnss_no_fix_stop_s + 0.1
    d = sup.update(inputs(late, gnss_quality=0, gnss_last_used_s=0.9, lane_held=True))
    assert "gnss_lost" in [r.value for r in d.reasons] and d.speed_scale == 0.0

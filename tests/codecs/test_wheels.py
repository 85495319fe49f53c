"""The wheel rule (sides, signs, ground units) and the motor units of each drive profile."""

from __future__ import annotations

import math

import pytest

from drivers import canopen_codec as co
from drivers.drive_config import DrivesConfig
from drivers.drive_profiles import CIA402, ZLAC8015D, get_profile
from drivers.wheels import (
    WHEEL_NAMES,
    WheelChannel,
    WheelUnits,
    channel_sign,
    side_means,
    wheel_side,
)


def test_every_wheel_name_has_its_side():
    assert WHEEL_NAMES == (
        "front_left",
        "middle_left",
        "rear_left",
        "front_right",
        "middle_right",
        "rear_right",
    )
    assert [wheel_side(w) for w in WHEEL_NAMES] == ["left"] * 3 + ["right"] * 3
    with pytest.raises(ValueError, match="'left_front' is on neither side"):
        wheel_side("left_front")
    assert channel_sign(True) == -1.0 and channel_sign(False) == 1.0


def test_the_shipped_wheel_table():
    """Node 1 turns the front wheels, node 2 the rear ones; the right motors are mirrored."""
    assert DrivesConfig().wheel_channels == (
        WheelChannel("front_left", 1, 1, "left", 1.0),
        WheelChannel("front_right", 1, 2, "right", -1.0),
        WheelChannel("rear_left", 2, 1, "left", 1.0),
        WheelChannel("rear_right", 2, 2, "right", -1.0),
    )


def test_side_means():
    assert side_means({"left": [0.1, 0.3], "right": [-0.5]}) == pytest.approx((0.2, -0.5))


def test_wheel_units_shipped_wheel():
    u = DrivesConfig().units  # r = 0.15 m, direct drive, 4096 counts
    assert u == WheelUnits(0.15, 1.0, 4096)
    assert u.mps_to_rpm(1.0) == pytest.approx(63.66197724)  # 60 / (2 pi 0.15)
    assert u.rpm_to_mps(63.66197724) == pytest.approx(1.0)
    assert u.mps_per_rpm == pytest.approx(0.01570796327)
    assert u.m_per_count == pytest.approx(2.300971e-4, rel=1e-6)  # 2 pi 0.15 / 4096


def test_wheel_units_geared_wheel():
    u = WheelUnits(radius_m=0.2, gear_ratio=30.0, counts_per_rev=2000)
    assert u.mps_to_rpm(0.5) == pytest.approx(716.19724)  # 0.5 / (2 pi 0.2) * 60 * 30
    assert u.rpm_to_mps(716.19724) == pytest.approx(0.5)
    assert u.m_per_count == pytest.approx(2.0943951e-5)  # 2 pi 0.2 / (2000 * 30)
    for bad in ((0.0, 1.0, 4096), (0.15, -1.0, 4096), (0.15, 1.0, 0)):
        with pytest.raises(ValueError, match="must be positive"):
            WheelUnits(*bad)


def test_zlac_units():
    """Targets in rpm, actual velocity in 0.1 rpm, 4096 counts whatever is configured."""
    assert ZLAC8015D.subindices == (1, 2)
    assert ZLAC8015D.target_value(19.6, 2000) == 20
    assert ZLAC8015D.target_value(-19.4, 2000) == -19
    assert ZLAC8015D.target_rpm(20, 2000) == 20.0
    assert ZLAC8015D.actual_value(12.34, 2000) == 123
    assert ZLAC8015D.actual_rpm(-123, 2000) == pytest.approx(-12.3)
    assert ZLAC8015D.cpr(None) == 4096 and ZLAC8015D.cpr(2000) == 4096
    assert ZLAC8015D.accel_value(1000.0, 4096) == 1000  # ms from 0 to 1000 rpm
    assert ZLAC8015D.accel_value(31.83, 4096) == 31417


def test_cia402_units_and_limits():
    """Increments per second without a factor group; targets clamp, actual values wrap."""
    assert CIA402.subindices == (0,)
    assert CIA402.target_value(30.0, 2000) == 1000  # 30 rpm x 2000 / 60
    assert CIA402.target_rpm(1000, 2000) == pytest.approx(30.0)
    assert CIA402.actual_value(-30.0, 2000) == -1000
    assert CIA402.target_value(1e12, 4096) == co.INT32_MAX
    assert CIA402.target_value(-1e12, 4096) == co.INT32_MIN
    assert CIA402.actual_value(3.2e7, 4096) == co.wrap_int32(round(3.2e7 * 4096 / 60))
    assert CIA402.actual_value(3.2e7, 4096) < 0  # beyond INTEGER32 it wraps, as a drive's
    assert CIA402.accel_value(3000.0, 4096) == 204800
    assert CIA402.accel_rpm_per_s(204800, 4096) == pytest.approx(3000.0)
    with pytest.raises(ValueError, match="cia402 needs the encoder's counts"):
        CIA402.cpr(None)
    assert get_profile("cia402") is CIA402
    with pytest.raises(ValueError, match="unknown drive profile 'x'"):
        get_profile("x")


def test_int32_helpers():
    assert co.wrap_int32((1 << 31) + 5) == -(1 << 31) + 5
    assert co.wrap_int32(-(1 << 31) - 1) == (1 << 31) - 1
    assert co.clamp_int32(1 << 40) == (1 << 31) - 1 and co.clamp_int32(-7) == -7
    assert math.isclose(WheelUnits(0.15, 1.0, 4096).rpm_to_mps(0.0), 0.0)

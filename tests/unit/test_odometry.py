"""Skid-steer odometry from encoder counts, and the kinematic vehicle it should agree with."""

from __future__ import annotations

import math

import pytest

from drivers.drive_config import DrivesConfig
from drivers.odometry import SkidSteerOdometry, count_delta, integrate, odometry_increment
from mower_base.messages import WheelState
from sim_hw.vehicle import SkidSteerVehicle

R, CPR, TRACK = 0.15, 4096, 0.6
M_PER_COUNT = 2 * math.pi * R / CPR


def states(t, fl, rl, fr, rr, v_left=math.nan, v_right=math.nan):
    return [
        WheelState(t, "front_left", v_left, fl),
        WheelState(t, "rear_left", v_left, rl),
        WheelState(t, "front_right", v_right, fr),
        WheelState(t, "rear_right", v_right, rr),
    ]


def odo():
    return SkidSteerOdometry(radius_m=R, gear_ratio=1.0, counts_per_rev=CPR, track_width_m=TRACK)


def test_count_delta_wraps():
    assert count_delta(5, 3) == 2
    assert count_delta(-(1 << 31), (1 << 31) - 1) == 1
    assert count_delta((1 << 31) - 1, -(1 << 31)) == -1
    assert count_delta(10, 65530, bits=16) == 16


def test_straight_and_first_call():
    o = odo()
    assert o.update(states(0.0, 0, 0, 0, 0)) is None
    inc = o.update(states(0.5, 4096, 4096, 4096, 4096))
    assert inc.distance_m == pytest.approx(2 * math.pi * R)
    assert inc.dyaw_rad == 0.0
    assert inc.dt_s == 0.5 and inc.speed_mps == pytest.approx(4 * math.pi * R)
    assert o.update([]) is None


def test_spin_in_place():
    o = odo()
    o.update(states(0.0, 0, 0, 0, 0))
    inc = o.update(states(1.0, -1000, -1000, 1000, 1000))
    assert inc.distance_m == pytest.approx(0.0)
    assert inc.dyaw_rad == pytest.approx(2 * 1000 * M_PER_COUNT / TRACK)
    assert inc.yaw_rate_radps == pytest.approx(inc.dyaw_rad)


def test_wrap_around_crossing_is_continuous():
    top = (1 << 31) - 100
    o = odo()
    o.update(states(0.0, top, top, top, top))
    inc = o.update(
        states(
            0.1,
            top + 300 - (1 << 32),
            top + 300 - (1 << 32),
            top + 300 - (1 << 32),
            top + 300 - (1 << 32),
        )
    )
    assert inc.distance_m == pytest.approx(300 * M_PER_COUNT)


def test_side_is_the_mean_of_its_wheels():
    o = odo()
    o.update(states(0.0, 0, 0, 0, 0))
    inc = o.update(states(0.1, 100, 300, 200, 200))  # a slipping rear-left wheel
    assert inc.distance_m == pytest.approx(200 * M_PER_COUNT)
    assert inc.dyaw_rad == pytest.approx(0.0)


def test_from_config_uses_gear_and_track():
    cfg = DrivesConfig()
    o = SkidSteerOdometry.from_config(cfg)
    assert o.track_width_m == cfg.track_width_m
    assert o.m_per_count == pytest.approx(2 * math.pi * 0.15 / 4096)


def test_full_circle_dead_reckoning_closes():
    # a circle of radius 1 m at v = 0.5 m/s: integrate 1 ms increments of the exact geometry
    v, radius = 0.5, 1.0
    w = v / radius
    vl, vr = v - w * TRACK / 2, v + w * TRACK / 2
    pose = (0.0, 0.0, 0.0)
    n = 1000
    dt = 2 * math.pi / w / n
    for _ in range(n):
        pose = integrate(pose, odometry_increment(vl * dt, vr * dt, TRACK, 0.0, dt))
    assert math.hypot(pose[0], pose[1]) < 1e-3
    assert pose[2] == pytest.approx(2 * math.pi, rel=1e-3)


def test_vehicle_model_arc_and_straight():
    veh = SkidSteerVehicle(TRACK)
    for _ in range(1000):
        veh.step(0.001, 0.5, 0.5)
    assert (veh.x_m, veh.y_m, veh.yaw_rad) == pytest.approx((0.5, 0.0, 0.0))
    veh = SkidSteerVehicle(TRACK)
    w = 0.2 / TRACK
    t = (math.pi / 2) / w  # quarter circle of radius v / w = 0.4 / (0.2/0.6) = 1.2 m
    steps = 10000
    for _ in range(steps):
        veh.step(t / steps, 0.3, 0.5)
    assert veh.yaw_rad == pytest.approx(math.pi / 2)
    assert veh.x_m == pytest.approx(1.2) and veh.y_m == pytest.approx(1.2)


def test_speed_is_the_drives_measurement_not_counts_over_receive_gaps():
    """Feedback that arrives in bursts: the distance still adds up from the counts, but the
    speed and yaw rate are the drives' own readings, not counts over the receive-time gap."""
    o = odo()
    v_l, v_r = 0.48, 0.52
    o.update(states(0.0, 0, 0, 0, 0, v_l, v_r))
    step = round(0.5 * 0.02 / M_PER_COUNT)  # 20 ms of travel at 0.5 m/s
    # two 20 ms feedback periods arrive 5 ms apart (the second poll came late)
    inc = o.update(states(0.005, 2 * step, 2 * step, 2 * step, 2 * step, v_l, v_r))
    assert inc.distance_m == pytest.approx(2 * step * M_PER_COUNT)
    assert inc.distance_m / inc.dt_s == pytest.approx(4.0, rel=0.02)  # counts over the gap
    assert inc.speed_mps == pytest.approx(0.5)
    assert inc.yaw_rate_radps == pytest.approx((v_r - v_l) / TRACK)
    # without velocity readings (NaN): counts over the gap, as before
    o2 = odo()
    o2.update(states(0.0, 0, 0, 0, 0))
    assert o2.update(states(0.04, 2 * step, 2 * step, 2 * step, 2 * step)).speed_mps == (
        pytest.approx(0.5, rel=0.02)
    )


def test_a_frozen_velocity_reading_is_caught_by_the_counts():
    """Counts say 0.5 m/s; the drives' velocity object says 0 (frozen 0x606C). Over one
    check window the two disagree and the speed comes from the counts; when the readings
    agree again (through bursty receive times) they are used again."""
    from drivers.odometry import CHECK_WINDOW_S

    o = odo()
    step = round(0.5 * 0.02 / M_PER_COUNT)  # counts per 20 ms at 0.5 m/s
    c, t, speeds = 0, 0.0, []
    o.update(states(t, c, c, c, c, 0.0, 0.0))
    for _ in range(round(2 * CHECK_WINDOW_S / 0.02)):
        t, c = t + 0.02, c + step
        speeds.append(o.update(states(t, c, c, c, c, 0.0, 0.0)).speed_mps)
    assert not o.velocity_trusted and o.counters["velocity_disagrees"] >= 1
    assert speeds[0] == 0.0  # trusted until the first window is judged
    assert speeds[-1] == pytest.approx(0.5, rel=0.02)
    # the velocity comes back (0.5 m/s) while feedback arrives in bursts of two
    for k in range(round(2 * CHECK_WINDOW_S / 0.02)):
        t, c = t + (0.035 if k % 2 else 0.005), c + step
        inc = o.update(states(t, c, c, c, c, 0.5, 0.5))
    assert o.velocity_trusted
    assert inc.speed_mps == 0.5

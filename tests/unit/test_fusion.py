"""Pose EKF driven by the simulated receivers along a 20 m row at mowing speed.

The true trajectory is integrated here; the GNSS and IMU emitters turn it into bytes, the
real codecs decode them, and wheel odometry is synthesized with noise and a scale error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from drivers.nmea import NmeaStream, frame, render_gga, render_gst, render_hdt
from drivers.witmotion import WitMotionStream
from mower_base.messages import GnssFix, GnssHeading, ImuSample, Odometry
from mower_ctl.config.pose import FusionConfig, GnssConfig, ImuConfig
from mower_ctl.fusion import GST_SIGMA_MAX_M, PoseEkf
from mower_ctl.geo import LocalFrame, RowFrame, wrap_pi
from sim_hw.gnss_emitter import Degradation, GnssEmitter, GnssSimParams
from sim_hw.imu_emitter import ImuEmitter, ImuSimParams
from sim_hw.state import TrueState

DATUM = (36.2, 117.1, 150.0)
LEVER = (0.30, 0.10)  # antenna forward and left of the reference point
ROW = RowFrame((5.0, -3.0), 30.0)  # a 20 m row, bearing 30 deg
DT = 0.01
ODO_PERIOD = 0.02


@dataclass
class Run:
    t: list[float] = field(default_factory=list)
    err_xy: list[float] = field(default_factory=list)
    err_yaw: list[float] = field(default_factory=list)
    err_lateral: list[float] = field(default_factory=list)  # in ROW's frame
    err_along: list[float] = field(default_factory=list)
    sigma_xy: list[float] = field(default_factory=list)
    sigma_lateral: list[float] = field(default_factory=list)  # the filter's, across ROW
    gnss_age: list[float] = field(default_factory=list)
    ekf: PoseEkf | None = None

    def arr(self, name: str, t0: float = -1.0, t1: float = 1e9) -> np.ndarray:
        t = np.array(self.t)
        sel = (t >= t0) & (t <= t1)
        return np.array(getattr(self, name))[sel]


def simulate(
    schedule: tuple[Degradation, ...] = (),
    duration_s: float = 40.0,
    odo_scale: float = 1.02,
    heading: str = "HDT",
    seed: int = 7,
    fusion: FusionConfig | None = None,
    heading_offset_deg: float = 0.0,
    imu_yaw_offset_deg: float = 0.0,
    extra=None,
) -> Run:
    """``extra(t, state)``: more messages for the filter at each step (e.g. row fits)."""
    rng = np.random.default_rng(seed)
    gnss = GnssEmitter(
        GnssSimParams(
            datum=DATUM,
            lever_arm_m=LEVER,
            schedule=schedule,
            heading=heading,
            heading_offset_deg=heading_offset_deg,
            seed=seed,
        )
    )
    imu = ImuEmitter(ImuSimParams(yaw_offset_deg=imu_yaw_offset_deg, seed=seed + 1))
    nmea, wit = NmeaStream(), WitMotionStream()
    ekf = PoseEkf(
        DATUM,
        fusion or FusionConfig(),
        GnssConfig(
            lever_arm_x_m=LEVER[0],
            lever_arm_y_m=LEVER[1],
            heading_sigma_deg=0.2,
            heading_offset_deg=heading_offset_deg,
        ),
        ImuConfig(yaw_offset_deg=imu_yaw_offset_deg),
    )
    x, y = ROW.to_enu(0.0, 0.0)
    yaw = ROW.yaw_rad
    v = 0.5
    run = Run(ekf=ekf)
    next_odo = ODO_PERIOD
    slip = 0.0
    t = 0.0
    steps = round(duration_s / DT)
    for i in range(steps):
        t0, t = i * DT, (i + 1) * DT
        # True motion: mowing speed with gentle steering corrections along the row.
        w = 0.04 * math.sin(0.4 * t) + 0.02 * math.sin(1.3 * t)
        yaw_mid = yaw + 0.5 * w * DT
        x += v * math.cos(yaw_mid) * DT
        y += v * math.sin(yaw_mid) * DT
        yaw = wrap_pi(yaw + w * DT)
        st = TrueState(x, y, yaw, v, w)
        msgs: list = []
        msgs += nmea.feed(gnss.step(t0, t, st), t)
        msgs += wit.feed(imu.step(t0, t, st), t)
        if t >= next_odo - 1e-9:
            next_odo += ODO_PERIOD
            # Wheel slip: a slowly wandering 1 % (Gauss-Markov, 5 s) on top of the scale error,
            # white encoder noise, and a skid-steer yaw rate that is worse still.
            a = math.exp(-ODO_PERIOD / 5.0)
            slip = a * slip + math.sqrt(1 - a * a) * 0.01 * rng.standard_normal()
            d = (v * (odo_scale + slip) + 0.01 * rng.standard_normal()) * ODO_PERIOD
            dyaw = (w * 1.05 + 0.05 * rng.standard_normal()) * ODO_PERIOD
            msgs.append(Odometry(t, ODO_PERIOD, d, dyaw, d / ODO_PERIOD, dyaw / ODO_PERIOD))
        if extra is not None:
            msgs += extra(t, st)
        for m in msgs:
            ekf.handle(m)
        if i % 2 == 1:
            p = ekf.pose(t)
            run.t.append(t)
            run.err_xy.append(math.hypot(p.x_m - x, p.y_m - y))
            run.err_yaw.append(abs(wrap_pi(p.yaw_rad - yaw)))
            (s_est, d_est), (s_true, d_true) = ROW.to_row(p.x_m, p.y_m), ROW.to_row(x, y)
            run.err_lateral.append(d_est - d_true)
            run.err_along.append(s_est - s_true)
            run.sigma_xy.append(p.sigma_xy_m)
            b = math.radians(ROW.bearing_deg)
            u = np.array([-math.cos(b), math.sin(b)])  # +d in ENU
            run.sigma_lateral.append(math.sqrt(max(0.0, float(u @ ekf.ekf.P[:2, :2] @ u))))
            run.gnss_age.append(p.gnss_age_s)
    return run


def test_rtk_fixed_row_accuracy() -> None:
    run = simulate()
    err = run.arr("err_xy", 2.0)
    rms = float(np.sqrt(np.mean(err**2)))
    yaw_err = run.arr("err_yaw", 2.0)
    assert rms <= 0.03
    assert float(yaw_err.max()) <= math.radians(1.0)
    # Honest: the reported sigma is of the size of the error.
    sig = run.arr("sigma_xy", 2.0)
    assert float(np.mean(err <= 3.0 * sig)) >= 0.95
    assert float(sig.max()) < 0.05
    assert float(run.arr("gnss_age", 2.0).max()) <= 0.11
    ekf = run.ekf
    assert ekf is not None
    assert ekf.counters.get("gnss_rejected", 0) <= 2
    # The gyro bias (0.004 rad/s in the simulator) and the odometry scale (1.02) are learnt.
    assert ekf.gyro_bias_radps == pytest.approx(0.004, abs=0.0015)
    assert ekf.odo_scale == pytest.approx(1.02, abs=0.025)  # 2 % scale + 1 % wandering slip


def test_mounting_offsets_from_config() -> None:
    # Antenna baseline across the vehicle (reported heading = vehicle heading + 90) and an
    # IMU mounted rotated by -30 deg: with the offsets configured, nothing changes.
    run = simulate(duration_s=15.0, heading_offset_deg=90.0, imu_yaw_offset_deg=-30.0)
    err = run.arr("err_xy", 2.0)
    assert float(np.sqrt(np.mean(err**2))) <= 0.03
    assert float(run.arr("err_yaw", 2.0).max()) <= math.radians(1.0)
    assert run.ekf is not None and run.ekf.counters.get("heading_rejected", 0) == 0


def test_gnss_silent_10s_drift_and_growing_sigma() -> None:
    run = simulate((Degradation(20.0, 30.0, "silent"),))
    t = np.array(run.t)
    i0 = int(np.searchsorted(t, 20.0))
    i1 = int(np.searchsorted(t, 30.0)) - 1
    drift = run.err_xy[i1]
    assert drift <= 0.3
    assert run.gnss_age[i1] == pytest.approx(10.0, abs=0.15)
    # Covariance grows through the outage, and still covers the error.
    s = np.array(run.sigma_xy[i0 : i1 + 1])
    assert s[-1] > 3.0 * s[0]
    per_second = s[::50]
    assert np.all(np.diff(per_second) > 0.0)
    assert drift <= 3.0 * s[-1]
    # And comes back after the outage.
    assert max(run.arr("err_xy", 32.0)) <= 0.06
    assert run.arr("gnss_age", 32.0).max() <= 0.11


def test_2m_jump_is_rejected_and_counted() -> None:
    run = simulate((Degradation(20.0, 21.0, offset_enu_m=(2.0, 0.0)),), duration_s=30.0)
    ekf = run.ekf
    assert ekf is not None
    assert ekf.counters["gnss_rejected"] >= 10  # the 10 jumped epochs
    assert ekf.counters["gnss_rejected"] <= 12
    assert max(run.arr("err_xy", 19.0, 23.0)) <= 0.05


def test_a_lasting_offset_resets_the_position_after_the_configured_time() -> None:
    # A wrong RTK fix (or a filter that has drifted): the fixes agree with one another but not
    # with the filter. A 1 s jump is an outlier (above); 2 s of nothing but rejections is a
    # filter that the gate would otherwise lock out for good.
    offset = (0.6, -0.4)
    run = simulate((Degradation(20.0, 40.0, offset_enu_m=offset),), duration_s=30.0)
    ekf = run.ekf
    assert ekf is not None
    after = FusionConfig().gnss_reset_after_s
    assert ekf.counters["gnss_reset"] == 1
    assert ekf.last_reset_s == pytest.approx(20.0 + after, abs=0.11)
    assert 10 * after - 1 <= ekf.counters["gnss_rejected"] <= 10 * after + 1
    # Before the reset it dead-reckons on (and stays near the truth); after, it follows the
    # fixes, and accepts them again.
    assert max(run.arr("err_xy", 19.0, 20.0 + after - 0.05)) <= 0.06
    err = run.arr("err_xy", 20.0 + after + 0.5)
    assert np.all(np.abs(err - math.hypot(*offset)) <= 0.06)
    assert run.arr("gnss_age", 20.0 + after + 0.5).max() <= 0.11


def test_with_the_reset_off_the_gate_refuses_every_later_fix() -> None:
    run = simulate(
        (Degradation(20.0, 40.0, offset_enu_m=(0.6, -0.4)),),
        duration_s=30.0,
        fusion=FusionConfig(gnss_reset_after_s=0.0),
    )
    ekf = run.ekf
    assert ekf is not None and "gnss_reset" not in ekf.counters
    assert ekf.counters["gnss_rejected"] >= 99
    assert run.gnss_age[-1] == pytest.approx(10.0, abs=0.15)


def test_degraded_float_and_no_fix() -> None:
    run = simulate(
        (Degradation(10.0, 15.0, "rtk_float"), Degradation(15.0, 18.0, "no_fix")),
        duration_s=25.0,
        heading="KSXT",
    )
    # Float: decimetres allowed; no fix: predict only (age grows to 3 s), nothing used.
    assert max(run.arr("err_xy", 10.0, 18.0)) <= 0.3
    t = np.array(run.t)
    assert run.gnss_age[int(np.searchsorted(t, 18.0)) - 1] == pytest.approx(3.0, abs=0.15)
    assert max(run.arr("err_xy", 21.0)) <= 0.05


def test_predict_only_covariance_grows_without_any_input() -> None:
    ekf = PoseEkf(DATUM)
    assert math.isinf(ekf.pose(0.0).sigma_xy_m)
    ekf.handle(GnssHeading(0.0, 90.0))
    ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 4, sigma_lat_m=0.01, sigma_lon_m=0.01))
    p0 = ekf.pose(0.0)
    assert p0.x_m == pytest.approx(0.0, abs=1e-6) and p0.yaw_rad == pytest.approx(0.0, abs=1e-9)
    sig = [ekf.pose(t).sigma_xy_m for t in (0.0, 1.0, 2.0, 5.0, 10.0)]
    assert all(b > a for a, b in zip(sig, sig[1:], strict=False))
    assert ekf.pose(10.0).gnss_age_s == pytest.approx(10.0)
    # A fix of an unused quality (dead reckoning, no GST) is not a position update.
    ekf.handle(GnssFix(10.0, DATUM[0], DATUM[1], DATUM[2], 6))
    assert ekf.counters["gnss_unusable"] == 1 and ekf.pose(10.0).gnss_age_s == pytest.approx(10.0)
    # Invalid headings are counted, not used.
    ekf.handle(GnssHeading(10.0, float("nan"), valid=False))
    assert ekf.counters["heading_invalid"] == 1


def test_imu_yaw_alone_initializes_and_tracks_heading() -> None:
    ekf = PoseEkf(DATUM, imu=ImuConfig(yaw_offset_deg=10.0))
    for i in range(50):
        ekf.handle(
            ImuSample(0.1 * i, gyro_radps=(0.0, 0.0, 0.0), rpy_rad=(0.0, 0.0, math.radians(40.0)))
        )
    p = ekf.pose(5.0)
    assert p.yaw_rad == pytest.approx(math.radians(30.0), abs=1e-3)
    assert p.sigma_yaw_rad < math.radians(3.0)


def test_scalar_gate_is_the_chi_square_of_the_innovation() -> None:
    """One-quantity updates gate on y^2 / S (what a solve gives for 1x1), accept below the
    gate, reject above it, and count a non-positive S as singular."""
    ekf = PoseEkf(DATUM)
    H = np.zeros((1, ekf.x.size))
    H[0, 4] = 1.0  # any one state
    s_want = float(ekf.P[4, 4]) + 0.01
    gate = 3.84
    y_edge = math.sqrt(gate * s_want)
    assert ekf._update(
        "t", np.array([[0.99 * y_edge]]), H, np.zeros((1, 1)), np.eye(1) * 0.01, gate
    )
    ekf = PoseEkf(DATUM)
    assert not ekf._update(
        "t", np.array([[1.01 * y_edge]]), H, np.zeros((1, 1)), np.eye(1) * 0.01, gate
    )
    assert ekf.counters == {"t_rejected": 1}
    ekf.P[4, 4] = 0.0
    assert not ekf._update("t", np.array([[0.1]]), H, np.zeros((1, 1)), np.zeros((1, 1)), gate)
    assert ekf.counters["t_singular"] == 1


def test_a_jump_alone_keeps_the_receivers_mode_of_the_moment() -> None:
    # gnss-jump and rtk-float overlapping: the fixes are float *and* offset, in either order
    for order in (1, -1):
        sched = (Degradation(5.0, 15.0, "rtk_float"), Degradation(8.0, 12.0, offset_enu_m=(1, 0)))
        em = GnssEmitter(GnssSimParams(schedule=sched[::order]))
        assert em.mode_at(10.0) == ("rtk_float", (1.0, 0.0))
        assert em.mode_at(13.0) == ("rtk_float", (0.0, 0.0))
        assert em.mode_at(16.0) == ("rtk_fixed", (0.0, 0.0))


def test_an_impossible_altitude_through_the_codec_never_moves_the_position() -> None:
    """A receiver at rest 30 m east and 20 m north of the datum; after 2 s of good RTK fixes
    its GGA altitude reads 1e12 m for longer than the gate's reset time. The fusion's ECEF
    step would put such a fix thousands of km away horizontally (and the reset would follow
    it): the codec drops those fixes, so the position stays where the good fixes put it."""
    local = LocalFrame(*DATUM)
    east_m, north_m = 30.0, 20.0
    lat, lon, h = local.to_geodetic(east_m, north_m, 0.0)
    e_bad, n_bad, _u = local.to_enu(lat, lon, 1e12)
    assert math.hypot(e_bad - east_m, n_bad - north_m) > 1e6  # what the bad fix would do
    nmea, ekf = NmeaStream(), PoseEkf(DATUM)
    good_s = 2.0
    end_s = good_s + FusionConfig().gnss_reset_after_s + 3.0
    poses = []
    for i in range(round(end_s / 0.1)):
        t = 0.1 * i
        tod = 43200.0 + t
        alt_msl_m = h if t < good_s else 1e12
        data = (
            render_gst(tod, 0.01, 0.01, 0.02)
            + render_gga(tod, lat, lon, 4, alt_msl_m=alt_msl_m, age_s=1.0)
            + render_hdt(90.0)
        )
        for m in nmea.feed(data, t):
            ekf.handle(m)
        ekf.handle(Odometry(t, 0.1, 0.0, 0.0, 0.0, 0.0))
        poses.append(ekf.pose(t))
    at_last_good = poses[round(good_s / 0.1) - 1]
    assert at_last_good.x_m == pytest.approx(east_m, abs=0.01)
    assert at_last_good.y_m == pytest.approx(north_m, abs=0.01)
    moved_m = [math.hypot(p.x_m - east_m, p.y_m - north_m) for p in poses[round(good_s / 0.1) :]]
    assert max(moved_m) < 0.01
    assert "gnss_reset" not in ekf.counters and "gnss_rejected" not in ekf.counters
    n_bad_fixes = round((end_s - good_s) / 0.1)
    assert nmea.stats.rejects == {"implausible_altitude": n_bad_fixes}
    assert nmea.stats.fixes[4] == round(good_s / 0.1)
    # Not a frozen filter: it predicts on without the dropped fixes, its sigma growing.
    assert poses[-1].gnss_age_s == pytest.approx(end_s - 0.1 - (good_s - 0.1), abs=1e-6)
    assert poses[-1].sigma_xy_m > at_last_good.sigma_xy_m


def test_a_gst_sigma_that_overflows_its_square_never_reaches_the_update() -> None:
    """Through the codec a GST sigma of 1e200 m is dropped (the fix keeps the table's sigma);
    handed to the fusion directly, a sigma it cannot square, or a negative one, makes the fix
    unusable. (Before, sigma**2 raised OverflowError out of ``handle``.)"""
    nmea, ekf = NmeaStream(), PoseEkf(DATUM)
    ekf.handle(GnssHeading(0.0, 90.0))
    for i, sigma in enumerate(("0.010", "1e200", "-0.5")):
        data = frame(f"GPGST,12000{i}.00,0.2,0.01,0.01,0.0,{sigma},{sigma},0.03")
        data += render_gga(43200.0 + i, DATUM[0], DATUM[1], 4, alt_msl_m=DATUM[2])
        for m in nmea.feed(data, float(i)):
            ekf.handle(m)
    assert nmea.stats.rejects == {"implausible_sigma": 2}
    assert ekf.counters["gnss_init"] == 1 and ekf.counters["gnss_accepted"] == 2
    assert ekf.pose(2.0).sigma_xy_m < 0.05
    for sigma in (1e200, 1e7, -0.5, 0.0):
        ekf.handle(
            GnssFix(3.0, DATUM[0], DATUM[1], DATUM[2], 4, sigma_lat_m=sigma, sigma_lon_m=0.01)
        )
    assert ekf.counters["gnss_unusable"] == 4 and ekf.counters["gnss_accepted"] == 2
    ekf.handle(
        GnssFix(3.0, DATUM[0], DATUM[1], DATUM[2], 4, sigma_lat_m=GST_SIGMA_MAX_M, sigma_lon_m=0.01)
    )
    assert ekf.counters["gnss_accepted"] == 3


def test_the_simulated_imu_saturates_at_its_full_scale_as_a_real_one():
    """A robot spun far past the WT901's 2000 deg/s and 16 g (a miscalibrated drive's wheel
    speeds, found by the configuration property test) reads full scale, not a crash."""
    from drivers.witmotion import ACCEL_SCALE, GYRO_SCALE, WitMotionStream
    from sim_hw.state import TrueState

    imu = ImuEmitter(ImuSimParams(seed=1))
    wild = TrueState(0.0, 0.0, 0.0, speed_mps=40.0, yaw_rate_radps=60.0, accel_mps2=500.0)
    data = imu.sample(0.01, wild)
    (s,) = WitMotionStream().feed(data)
    assert s.gyro_radps[2] == pytest.approx(32767 * GYRO_SCALE)
    assert s.accel_mps2[0] == pytest.approx(32767 * ACCEL_SCALE)
    assert s.accel_mps2[1] == pytest.approx(32767 * ACCEL_SCALE)  # 40 m/s x 60 rad/s


@pytest.mark.parametrize("limit_m", [0.015, 0.0])
def test_when_rtk_fixed_returns_the_pose_converges_in_steps_not_one_jump(limit_m) -> None:
    """Float for 10 s with its error 0.25 m off: the filter follows it (float fixes weigh
    little, but 10 s of them). When RTK fixed returns, each fix moves the position at most
    fixed_return_max_step_m (1.5 cm): the error shrinks over the epochs, not in one; with the
    limit off the first fixed epoch takes a larger part in one step."""
    fusion = FusionConfig(fixed_return_max_step_m=limit_m)
    run = simulate((Degradation(10.0, 20.0, "rtk_float", offset_enu_m=(0.25, 0.0)),),
                   duration_s=26.0, fusion=fusion)  # fmt: skip
    ekf = run.ekf
    assert ekf is not None
    before = float(run.arr("err_xy", 19.8, 20.0).mean())
    assert before > 0.08  # the filter was pulled off by the float
    steps = np.abs(np.diff(run.arr("err_xy", 19.9, 23.0)))  # 10 ms apart: a fix is a step
    if limit_m:
        assert steps.max() <= limit_m + 0.004, steps.max()
        assert ekf.counters["gnss_step_limited"] >= 3
    else:
        assert steps.max() > 0.04, steps.max()
        assert "gnss_step_limited" not in ekf.counters
    assert max(run.arr("err_xy", 23.0)) <= 0.03  # converged either way, within 3 s


def test_a_fixed_return_too_far_for_the_gate_still_resets_the_position() -> None:
    """The step limit acts on accepted fixes only. RTK fixed returning 1.5 m from a filter that
    followed a float jump is refused by the gate, and the reset after gnss_reset_after_s
    brings the position back, as without the limit: no lock-out in the recovery window."""
    run = simulate((Degradation(10.0, 20.0, "rtk_float", offset_enu_m=(1.5, 0.0)),),
                   duration_s=28.0)  # fmt: skip
    ekf = run.ekf
    assert ekf is not None
    assert run.arr("err_xy", 19.8, 20.0).mean() > 1.0  # it had followed the float off
    after = FusionConfig().gnss_reset_after_s
    assert ekf.last_reset_s == pytest.approx(20.0 + after, abs=0.11)  # reset by the fixes
    assert max(run.arr("err_xy", 20.0 + after + 1.0)) <= 0.03


def test_after_rtk_fixed_returns_a_heading_shares_the_epoch_s_step() -> None:
    """A heading moves the position too, through the covariance of position and yaw (broad
    after a float). In the window after RTK fixed returns, the fix and the heading of one
    epoch together move the position at most fixed_return_max_step_m; outside it, the
    heading is not limited."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import IV, IW, IX, IY, IYAW, PoseEkf

    limit = FusionConfig().fixed_return_max_step_m

    def moved_by_epoch(recovering: bool) -> float:
        ekf = PoseEkf(DATUM)
        ekf.handle(GnssHeading(0.0, 0.0))
        ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 5))  # float: 0.3 m
        ekf.handle(GnssFix(0.9, DATUM[0], DATUM[1], DATUM[2], 5))
        P = np.diag(np.diag(ekf.ekf.P))  # a standing robot (sure of its speed) after a float
        P[IX, IX] = P[IY, IY] = 0.3**2
        P[IV, IV] = P[IW, IW] = 0.01**2
        P[IYAW, IYAW] = math.radians(5.0) ** 2
        P[IX, IYAW] = P[IYAW, IX] = 0.8 * 0.3 * math.radians(5.0)  # position and yaw together
        ekf.ekf.P = P
        if recovering:  # RTK fixed 3 cm off, then this epoch's heading 4 deg off
            ekf.handle(GnssFix(1.0, DATUM[0] + 2.7e-7, DATUM[1], DATUM[2], 4))
        before = ekf.pose(1.0)
        fix = GnssFix(1.1, DATUM[0] + 2.7e-7, DATUM[1], DATUM[2], 4)
        heading = GnssHeading(1.1, 4.0)
        epoch = (heading, fix) if heading_first else (fix, heading)
        for msg in epoch if recovering else (heading,):
            ekf.handle(msg)
        after = ekf.pose(1.1)
        return math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)

    heading_first = False
    assert moved_by_epoch(recovering=True) <= limit + 1e-3
    assert moved_by_epoch(recovering=False) > 2 * limit
    heading_first = True  # the epoch's heading read before its fix: the same shared step
    assert moved_by_epoch(recovering=True) <= limit + 1e-3


def test_a_covariance_that_is_not_a_number_reads_as_unknown_never_as_sure() -> None:
    """A NaN in the position covariance (a bad update upstream): the pose's sigma, the sigma
    across a lane's rows are infinite (max(0.0, nan) is 0.0: it read as sure), and the
    along-row match is refused as ambiguous, not taken."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import IX, PoseEkf
    from mower_ctl.rowfit import AlongFix, RowFit, RowMeasurement

    ekf = PoseEkf(DATUM)
    ekf.handle(GnssHeading(0.0, ROW.bearing_deg))
    ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 4))
    ekf.ekf.P[IX, IX] = math.nan
    assert ekf.pose(0.0).sigma_xy_m == math.inf
    assert ekf.sigma_across_m(ROW.bearing_deg) == math.inf
    s0, d0 = ROW.to_row(0.0, 0.0)
    fit = RowFit(d0, 0.0, np.diag([0.02**2, math.radians(0.3) ** 2]), 10, 10, 0.02, 20.0)
    ekf._on_along(RowMeasurement(fit, ROW, 0.0, AlongFix(s0, 0.03, 10, 1.0)), 0.0, 1.0)
    assert ekf.counters["rows_along_ambiguous"] == 1 and "rows_along_accepted" not in ekf.counters

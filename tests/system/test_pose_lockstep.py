"""Lockstep: emitters -> real ptys -> drivers -> EKF, along a 20 m row; GNSS unplugged 10 s."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drivers.gnss import GnssDriver
from drivers.imu import ImuDriver
from mower_base.messages import Odometry
from mower_ctl.config import Config
from mower_ctl.config.pose import GnssConfig
from mower_ctl.fusion import PoseEkf
from mower_ctl.geo import RowFrame, wrap_pi
from sim_hw.gnss_emitter import GnssEmitter, GnssSimParams
from sim_hw.imu_emitter import ImuEmitter
from sim_hw.pty_device import PtyDevice
from sim_hw.state import TrueState

DT = 0.01


def test_row_through_ptys_with_unplug(tmp_path: Path) -> None:
    cfg = Config()
    datum = (36.2, 117.1, 150.0)
    row = RowFrame((0.0, 0.0), 120.0)
    gdev = PtyDevice(tmp_path / "gnss")
    idev = PtyDevice(tmp_path / "imu")
    gnss = GnssEmitter(GnssSimParams(datum=datum, lever_arm_m=(0.4, 0.0)), gdev)
    imu = ImuEmitter(device=idev)
    gcfg = GnssConfig(port=gdev.device_path, lever_arm_x_m=0.4)
    gd = GnssDriver(gcfg)
    idrv = ImuDriver(port=idev.device_path)
    ekf = PoseEkf(datum, cfg.fusion, gcfg, cfg.imu)
    gd.start(0.0)
    idrv.start(0.0)
    rng = np.random.default_rng(3)
    x, y = row.to_enu(0.0, 0.0)
    yaw, v = row.yaw_rad, 0.5
    errs, yaw_errs, t_log = [], [], []
    drift_at_replug = math.nan
    try:
        for i in range(round(40.0 / DT)):
            t0, t = i * DT, (i + 1) * DT
            w = 0.03 * math.sin(0.5 * t)
            x += v * math.cos(yaw + 0.5 * w * DT) * DT
            y += v * math.sin(yaw + 0.5 * w * DT) * DT
            yaw = wrap_pi(yaw + w * DT)
            st = TrueState(x, y, yaw, v, w)
            if i == round(15.0 / DT):
                gdev.unplug()
            if i == round(25.0 / DT):
                p = ekf.pose(t)
                drift_at_replug = math.hypot(p.x_m - x, p.y_m - y)
                assert not gd.health(t).ok and p.gnss_age_s > 9.9
                gdev.replug()
            gnss.step(t0, t, st)
            imu.step(t0, t, st)
            for m in gd.poll(t) + idrv.poll(t):
                ekf.handle(m)
            if i % 2 == 1:
                d = (v * 1.015 + 0.01 * rng.standard_normal()) * 0.02
                dy = (w + 0.05 * rng.standard_normal()) * 0.02
                ekf.handle(Odometry(t, 0.02, d, dy, d / 0.02, dy / 0.02))
            p = ekf.pose(t)
            t_log.append(t)
            errs.append(math.hypot(p.x_m - x, p.y_m - y))
            yaw_errs.append(abs(wrap_pi(p.yaw_rad - yaw)))
        health_end = (gd.health(40.0), idrv.health(40.0))
    finally:
        gd.close()
        idrv.close()
        gdev.close()
        idev.close()
    t_arr, e_arr, ye = np.array(t_log), np.array(errs), np.array(yaw_errs)
    fixed = (t_arr > 2.0) & (t_arr < 15.0)
    assert float(np.sqrt(np.mean(e_arr[fixed] ** 2))) <= 0.03
    assert float(ye[fixed].max()) <= math.radians(1.0)
    assert drift_at_replug <= 0.3
    back = t_arr > 28.0
    assert float(np.sqrt(np.mean(e_arr[back] ** 2))) <= 0.03
    assert health_end[0].counters["disconnects"] == 1
    assert health_end[0].ok and health_end[1].ok

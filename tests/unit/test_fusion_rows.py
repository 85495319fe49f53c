"""The row fit fused beside GNSS (mower_ctl/fusion.py ``on_rows``, issue 20): under RTK float
with a lateral bias the lane's trunk rows hold the lateral offset and the heading; the
position along the row stays GNSS's and the odometry's."""

from __future__ import annotations

import math

import numpy as np

from mower_ctl.config.pose import FusionConfig
from mower_ctl.rowfit import RowFit, RowMeasurement
from sim_hw.gnss_emitter import Degradation
from tests.unit.test_fusion import ROW, simulate

BIAS_M = 0.4  # the float solution's lateral error
LAG_S = 0.06  # a fit describes the scan's pose, a tick or two back
SIGMA_D_M, SIGMA_PSI_RAD = 0.02, math.radians(0.3)
LEFT = (-math.cos(math.radians(ROW.bearing_deg)), math.sin(math.radians(ROW.bearing_deg)))
FLOAT = (Degradation(0.0, 1e9, "rtk_float", offset_enu_m=(BIAS_M * LEFT[0], BIAS_M * LEFT[1])),)


def row_fits(seed: int = 3, every_s: float = 0.1):
    rng = np.random.default_rng(seed)
    history: list[tuple[float, object]] = []
    due = [every_s]

    def extra(t, st):
        history.append((t, st))
        if t < due[0] - 1e-9 or t < LAG_S + 0.05:
            return []
        due[0] += every_s
        t_scan, seen = min(history, key=lambda h: abs(h[0] - (t - LAG_S)))
        del history[: max(0, len(history) - 50)]
        d = ROW.to_row(seen.x_m, seen.y_m)[1] + SIGMA_D_M * rng.standard_normal()
        psi = seen.yaw_rad - ROW.yaw_rad + SIGMA_PSI_RAD * rng.standard_normal()
        cov = np.diag([SIGMA_D_M**2, SIGMA_PSI_RAD**2])
        return [RowMeasurement(RowFit(d, psi, cov, 10, 10, SIGMA_D_M, 20.0), ROW, t_scan)]

    return extra


def test_under_a_biased_float_the_rows_hold_the_lane():
    gnss_only = simulate(schedule=FLOAT)
    fused = simulate(schedule=FLOAT, extra=row_fits())
    late = 10.0
    lat_gnss = gnss_only.arr("err_lateral", late)
    lat = fused.arr("err_lateral", late)
    assert np.abs(lat_gnss).mean() > 0.25  # the float's bias, believed
    assert np.abs(lat).max() < 0.05 and math.sqrt(float(np.mean(lat**2))) < 0.02
    assert math.degrees(fused.arr("err_yaw", late).max()) < 1.0
    # nothing along the row: there it is the float's error, as without the rows
    along_gnss, along = gnss_only.arr("err_along", late), fused.arr("err_along", late)
    assert abs(float(np.mean(along)) - float(np.mean(along_gnss))) < 0.05
    c = fused.ekf.counters
    assert c["rows_accepted"] > 300 and c.get("rows_rejected", 0) < 0.02 * c["rows_accepted"]


def test_a_wrong_fit_is_gated_out():
    """A fit 1 m off (the wrong pair of rows, a hedge taken for a row) is refused by the gate
    and counted; the lateral stays where the good fits hold it."""
    good = row_fits()
    k = [0]

    def sometimes_wrong(t, st):
        out = good(t, st)
        for i, m in enumerate(out):
            k[0] += 1
            if k[0] % 10 == 0:
                f = m.fit
                wrong = RowFit(f.lateral_m + 1.0, f.heading_rad, f.cov, 10, 10, 0.02, 20.0)
                out[i] = RowMeasurement(wrong, m.rows, m.stamp_s)
        return out

    run = simulate(schedule=FLOAT, extra=sometimes_wrong, fusion=FusionConfig())
    c = run.ekf.counters
    assert c["rows_rejected"] >= 0.08 * (c["rows_accepted"] + c["rows_rejected"])
    assert np.abs(run.arr("err_lateral", 10.0)).max() < 0.05

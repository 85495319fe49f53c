"""The row fit fused beside GNSS (mower_ctl/fusion.py ``on_rows``, issue 20): under RTK float
with a lateral bias the lane's trunk rows hold the lateral offset and the heading; without a
map's trunks the position along the row stays GNSS's and the odometry's, with them the trunks
matched to the map hold it too.

Two fit models: ``row_fits`` gives fits whose errors are independent of one another (white),
and the filter is told so (``INDEPENDENT``: each fit and each fix taken as new, both settings
off), to test the gate, the resets and the along-row match on their own; ``orchard_row_fits``
gives fits as an orchard's trunks do (each fit's error its trunks', shared with the next), the
case the defaults are made for (``fusion.rows_reuse_max``, ``fusion.untrusted_correlation_s``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_ctl.config.pose import FusionConfig
from mower_ctl.rowfit import AlongFix, RowFit, RowMeasurement
from sim_hw.gnss_emitter import Degradation
from tests.unit.test_fusion import ROW, simulate

BIAS_M = 0.4  # the float solution's lateral error
# every fit and every float fix taken as independent of the last: row_fits' white errors
INDEPENDENT = FusionConfig(rows_reuse_max=1.0, untrusted_correlation_s=0.0)
# fits weighed by their new trunks, float fixes by their correlation time: the defaults (below)
TOLD = FusionConfig(rows_reuse_max=1000.0, untrusted_correlation_s=10.0)
LAG_S = 0.06  # a fit describes the scan's pose, a tick or two back
SIGMA_D_M, SIGMA_PSI_RAD = 0.02, math.radians(0.3)
LEFT = (-math.cos(math.radians(ROW.bearing_deg)), math.sin(math.radians(ROW.bearing_deg)))
FLOAT = (Degradation(0.0, 1e9, "rtk_float", offset_enu_m=(BIAS_M * LEFT[0], BIAS_M * LEFT[1])),)


ALONG_BIAS_M = 0.5
FLOAT_2D = (
    Degradation(
        0.0,
        1e9,
        "rtk_float",
        offset_enu_m=(
            BIAS_M * LEFT[0] + ALONG_BIAS_M * LEFT[1],
            BIAS_M * LEFT[1] - ALONG_BIAS_M * LEFT[0],
        ),
    ),
)


def scans(every_s: float):
    """``scan(t, state)``: every ``every_s`` the (stamp, true state) a scan LAG_S back saw,
    else None."""
    history: list[tuple[float, object]] = []
    due = [every_s]

    def scan(t, st):
        history.append((t, st))
        if t < due[0] - 1e-9 or t < LAG_S + 0.05:
            return None
        due[0] += every_s
        seen = min(history, key=lambda h: abs(h[0] - (t - LAG_S)))
        del history[: max(0, len(history) - 50)]
        return seen

    return scan


def row_fits(seed: int = 3, every_s: float = 0.1, along_sigma_m=None, alias_m=1.0):
    rng = np.random.default_rng(seed)
    scan = scans(every_s)

    def extra(t, st):
        if (seen_at := scan(t, st)) is None:
            return []
        t_scan, seen = seen_at
        d = ROW.to_row(seen.x_m, seen.y_m)[1] + SIGMA_D_M * rng.standard_normal()
        psi = seen.yaw_rad - ROW.yaw_rad + SIGMA_PSI_RAD * rng.standard_normal()
        cov = np.diag([SIGMA_D_M**2, SIGMA_PSI_RAD**2])
        along = None
        if along_sigma_m is not None:
            s = ROW.to_row(seen.x_m, seen.y_m)[0] + along_sigma_m * rng.standard_normal()
            along = AlongFix(s, along_sigma_m, 10, alias_m)
        fit = RowFit(d, psi, cov, 10, 10, SIGMA_D_M, 20.0)
        return [RowMeasurement(fit, ROW, t_scan, along)]

    return extra


def test_under_a_biased_float_the_rows_hold_the_lane():
    gnss_only = simulate(schedule=FLOAT, fusion=INDEPENDENT)
    fused = simulate(schedule=FLOAT, extra=row_fits(), fusion=INDEPENDENT)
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


SCATTER_M = 0.05  # the trunks off their planned places (1 sigma, across and along)
SPACING_M, WINDOW_M = 2.0, 10.0  # a trunk every 2 m; a fit uses those within 10 m along
RANGE_NOISE_M = 0.003  # what one scan adds of its own to a fit's lateral


def orchard_row_fits(seed: int = 3, every_s: float = 0.1, along_sigma_m=None, alias_m=1.0):
    """Fits as a scan of an orchard gives them: their error is where the trunks in view truly
    stand off the row lines (``SCATTER_M``), the same trunks scan after scan, so one fit's
    error stays with the next ones and changes only as trunks come into view and leave it;
    the covariance is the fit's own, sigma^2 (J^T J)^-1 from the trunks' scatter."""
    rng = np.random.default_rng(seed)
    trunk_s = np.arange(-20.0, 80.0, SPACING_M)
    off_d = rng.normal(0.0, SCATTER_M, size=(2, len(trunk_s)))  # each row's trunks, across
    off_s = rng.normal(0.0, SCATTER_M, size=(2, len(trunk_s)))  # and along
    scan = scans(every_s)

    def extra(t, st):
        if (seen_at := scan(t, st)) is None:
            return []
        t_scan, seen = seen_at
        s_true, d_true = ROW.to_row(seen.x_m, seen.y_m)
        use = np.abs(trunk_s - s_true) <= WINDOW_M
        a = np.concatenate([trunk_s[use], trunk_s[use]]) - s_true  # along, from the vehicle
        dd = np.concatenate([off_d[0, use], off_d[1, use]])
        n, sxx = len(a), float(np.sum((a - a.mean()) ** 2))
        slope = float(np.sum((a - a.mean()) * dd)) / sxx
        # the rows' lines through the displaced trunks: the vehicle seems off by their mean
        # offset at its own place (the intercept), turned by their slope
        d = d_true - (float(dd.mean()) - slope * float(a.mean()))
        d += RANGE_NOISE_M * rng.standard_normal()
        psi = seen.yaw_rad - ROW.yaw_rad - slope
        cov = np.diag([SCATTER_M**2 / n, SCATTER_M**2 / sxx])
        along = None
        if along_sigma_m is not None:
            ds = float(np.concatenate([off_s[0, use], off_s[1, use]]).mean())
            s = s_true - ds + along_sigma_m * rng.standard_normal()
            along = AlongFix(s, along_sigma_m, n, alias_m)
        fit = RowFit(d, psi, cov, n // 2, n // 2, SCATTER_M, float(np.ptp(a)))
        return [RowMeasurement(fit, ROW, t_scan, along)]

    return extra


def every_tenth_wrong(good):
    """``good``'s fits with every tenth 1 m off across the lane (the wrong pair of rows)."""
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

    return sometimes_wrong


def test_a_wrong_fit_is_gated_out():
    """A fit 1 m off (the wrong pair of rows, a hedge taken for a row) is refused by the gate
    and counted; the lateral stays where the good fits hold it."""
    sometimes_wrong = every_tenth_wrong(row_fits())
    run = simulate(schedule=FLOAT, extra=sometimes_wrong, fusion=INDEPENDENT)
    c = run.ekf.counters
    assert c["rows_rejected"] >= 0.08 * (c["rows_accepted"] + c["rows_rejected"])
    assert np.abs(run.arr("err_lateral", 10.0)).max() < 0.05


def test_with_the_maps_trunks_the_position_along_the_row_is_held_too():
    gnss_only = simulate(schedule=FLOAT_2D, fusion=INDEPENDENT)
    fused = simulate(schedule=FLOAT_2D, extra=row_fits(along_sigma_m=0.03), fusion=INDEPENDENT)
    late = 10.0
    assert float(np.mean(gnss_only.arr("err_along", late))) > 0.35  # the float's along bias
    along = fused.arr("err_along", late)
    assert np.abs(along).max() < 0.08 and math.sqrt(float(np.mean(along**2))) < 0.04
    assert np.abs(fused.arr("err_lateral", late)).max() < 0.05
    c = fused.ekf.counters
    assert c["rows_along_accepted"] > 300
    assert c.get("rows_along_rejected", 0) < 0.02 * c["rows_along_accepted"]


def test_an_along_fix_is_taken_only_while_the_filter_can_tell_one_tree_from_the_next():
    """A float fix (sigma 0.3 m) initializes the position: an along fix whose trees are 0.8 m
    apart (alias 0.4 m < 3 sigma) could have matched the neighbouring tree and is left out
    and counted; with trees 2 m apart (alias 1 m) it is taken and moves the position."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import PoseEkf
    from tests.unit.test_fusion import DATUM

    def filter_at_the_datum():
        ekf = PoseEkf(DATUM)
        ekf.handle(GnssHeading(0.0, ROW.bearing_deg))
        ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 5))  # float: the table's 0.3 m
        return ekf

    s0 = ROW.to_row(0.0, 0.0)[0]
    fit = RowFit(ROW.to_row(0.0, 0.0)[1], 0.0, np.diag([SIGMA_D_M**2, SIGMA_PSI_RAD**2]),
                 10, 10, SIGMA_D_M, 20.0)  # fmt: skip
    ekf = filter_at_the_datum()
    ekf.handle(RowMeasurement(fit, ROW, 0.0, AlongFix(s0 + 0.4, 0.03, 10, 0.4)))
    assert ekf.counters["rows_along_ambiguous"] == 1
    assert "rows_along_accepted" not in ekf.counters
    assert ROW.to_row(ekf.pose(0.0).x_m, ekf.pose(0.0).y_m)[0] == pytest.approx(s0, abs=1e-6)
    ekf = filter_at_the_datum()
    ekf.handle(RowMeasurement(fit, ROW, 0.0, AlongFix(s0 + 0.4, 0.03, 10, 1.0)))
    assert ekf.counters["rows_along_accepted"] == 1
    assert ROW.to_row(ekf.pose(0.0).x_m, ekf.pose(0.0).y_m)[0] == pytest.approx(s0 + 0.4, abs=0.01)


JUMP = (
    Degradation(0.0, 15.0, "rtk_float"),
    Degradation(15.0, 19.0, "rtk_float", offset_enu_m=(2.4, 1.8)),  # 3 m: a multipath jump
    Degradation(19.0, 1e9, "rtk_float"),
)


def test_a_float_jump_does_not_reset_a_position_the_trunks_hold():
    """A float fix 3 m off for 4 s: the gate refuses it; after gnss_reset_after_s the filter
    would take itself to be wrong and move to the fix, unless the map's trunks held both axes
    meanwhile. With them it stays; with the lateral rows alone it resets onto the jump."""
    held = simulate(schedule=JUMP, extra=row_fits(along_sigma_m=0.03), fusion=INDEPENDENT)
    c = held.ekf.counters
    assert c.get("gnss_reset", 0) == 0 and c["gnss_reset_refused_trunks"] >= 1
    assert np.abs(held.arr("err_along", 10.0)).max() < 0.08
    assert np.abs(held.arr("err_lateral", 10.0)).max() < 0.05
    lateral_only = simulate(schedule=JUMP, extra=row_fits(), fusion=INDEPENDENT)
    assert lateral_only.ekf.counters.get("gnss_reset", 0) >= 1


def late_rows(start_s: float, shift_m: float = 0.0, good=None):
    """The row fits from ``start_s`` on (before it the lane's rows were out of sight), each
    ``shift_m`` off across the lane (0: right); ``good``: the fits (default ``row_fits()``)."""
    good = good or row_fits()

    def extra(t, st):
        if t < start_s:
            return []
        out = good(t, st)
        for i, m in enumerate(out):
            f = m.fit
            moved = dataclasses.replace(f, lateral_m=f.lateral_m + shift_m)
            out[i] = RowMeasurement(moved, m.rows, m.stamp_s)
        return out

    return extra


def test_rows_refused_by_a_filter_that_followed_the_float_take_it_back():
    """20 s of float 0.4 m off across the lane with no rows in sight: the filter follows it
    and grows sure of it, so the gate refuses every fit of the rows once they come (the
    missions' canopy block: 280 s). After rows_reset_after_s of agreeing refused fits the
    filter is moved onto them (a position reset: the supervisor pauses over it); without
    the escape it stays off."""
    start = 20.0
    locked = simulate(
        schedule=FLOAT,
        extra=late_rows(start),
        fusion=dataclasses.replace(INDEPENDENT, rows_reset_after_s=0.0),
    )
    c = locked.ekf.counters
    assert c["rows_rejected"] > 100 and "rows_reset" not in c
    assert np.abs(locked.arr("err_lateral", start + 5.0)).min() > 0.25  # the float's, believed
    run = simulate(schedule=FLOAT, extra=late_rows(start), fusion=INDEPENDENT)
    c = run.ekf.counters
    assert c["rows_reset"] == 1 and c["rows_accepted"] > 100
    assert run.ekf.reset_count == 1
    after = FusionConfig().rows_reset_after_s
    assert start + after <= run.ekf.last_reset_s <= start + 2.0 * after + 1.0
    shift = math.hypot(*run.ekf.last_reset_shift_m)
    assert 0.3 < shift < 0.5
    lat = run.arr("err_lateral", start + 2.0)
    assert np.abs(lat).max() < 0.05
    # weighed by their correlation time (TOLD, the defaults) the float's 20 s count as two
    # fixes: the filter stays unsure of them and takes an orchard's rows as they come, with no
    # lock-out to escape, and its sigma covers its error
    fits = late_rows(start, good=orchard_row_fits())
    honest = simulate(schedule=FLOAT, extra=fits, fusion=TOLD)
    c = honest.ekf.counters
    assert "rows_reset" not in c and honest.ekf.reset_count == 0
    assert c["rows_accepted"] > 300 and c.get("rows_rejected", 0) < 0.02 * c["rows_accepted"]
    lat = honest.arr("err_lateral", start + 2.0)
    assert np.abs(lat).max() < 0.05
    # the first fit of the lane counts whole, and this one is 3 of its sigmas off (its trunks
    # stand to one side): for 3 s the error is outside 2 sigma, then inside it
    assert np.mean(np.abs(lat) <= 2 * honest.arr("sigma_lateral", start + 2.0)) >= 0.9
    late = honest.arr("err_lateral", start + 5.0)
    assert np.all(np.abs(late) <= 2 * honest.arr("sigma_lateral", start + 5.0))


def test_another_lanes_rows_or_rows_that_disagree_with_rtk_fixed_move_nothing():
    """Fits a lane's width off (another lane's rows) are refused for good: never farther than
    rows_reset_max_m. Fits 0.4 m off while RTK fixed is in use are the wrong ones: refused
    and counted, the position stays RTK's."""
    far = simulate(schedule=FLOAT, extra=late_rows(20.0, shift_m=2.8 - BIAS_M))
    assert "rows_reset" not in far.ekf.counters and far.ekf.reset_count == 0
    fixed = simulate(extra=late_rows(5.0, shift_m=0.4))
    c = fixed.ekf.counters
    assert "rows_reset" not in c and c["rows_reset_refused_fixed"] >= 1
    assert fixed.ekf.reset_count == 0
    assert np.abs(fixed.arr("err_lateral", 10.0)).max() < 0.05


def test_a_standing_robot_s_fits_or_one_row_s_never_unlock_a_filter_sure_of_its_float():
    """A filter made sure of a float position by 100 fixes on one spot (told they are
    independent: the defaults weigh them as the one fix their correlation time allows, and
    the filter, unsure, takes the first fit), then fits 0.4 m off for 3 s. Standing still,
    each scan shows the same scene: they agree with one another whatever is wrong with them,
    so they never move the filter. Nor do fits that rest on one row only."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import PoseEkf
    from tests.unit.test_fusion import DATUM

    for left, right in ((10, 10), (10, 0)):
        ekf = PoseEkf(DATUM, INDEPENDENT)
        ekf.handle(GnssHeading(0.0, ROW.bearing_deg))
        for k in range(100):
            ekf.handle(GnssFix(0.1 * k, DATUM[0], DATUM[1], DATUM[2], 5))
        pose = ekf.pose()
        d0 = ROW.to_row(pose.x_m, pose.y_m)[1]
        cov = np.diag([SIGMA_D_M**2, SIGMA_PSI_RAD**2])
        for k in range(30):
            fit = RowFit(d0 + 0.4, 0.0, cov, left, right, SIGMA_D_M, 20.0)
            ekf.handle(RowMeasurement(fit, ROW, 10.0 + 0.1 * k))
        c = ekf.counters
        assert c["rows_rejected"] == 30 and "rows_reset" not in c and ekf.reset_count == 0


def _escape_filter():
    """A filter whose row-fit escape is judged directly (fusion.PoseEkf._rows_locked_out)."""
    from mower_base.scenario import World
    from mower_ctl.config import Config
    from mower_ctl.fusion import PoseEkf

    return PoseEkf.from_config(Config(), World().datum)


def _both_rows_fit(t_s: float):
    from types import SimpleNamespace

    return SimpleNamespace(fit=SimpleNamespace(trunks_left=3, trunks_right=3), stamp_s=t_s)


def test_the_escape_s_run_restarts_after_a_gap_in_the_fits():
    """Refused fits 0.1 s apart that agree, while the robot drives: the run is judged once it
    spans rows_reset_after_s. A gap of more than ROWS_RESET_MAX_GAP_S (no fit: a lane's end,
    a turn) starts it again, so fits from both sides of a gap are never judged together."""
    from mower_ctl.fusion import ROWS_RESET_MAX_GAP_S

    after = FusionConfig().rows_reset_after_s
    ekf = _escape_filter()
    verdicts = [ekf._rows_locked_out(_both_rows_fit(0.1 * k), 0.3, 0.1 * k) for k in range(11)]
    assert verdicts[-1] and not any(verdicts[:-1])  # at 1.0 s: judged, and locked out
    ekf = _escape_filter()
    for k in range(6):  # 0.5 s of the run, then a gap
        assert not ekf._rows_locked_out(_both_rows_fit(0.1 * k), 0.3, 0.1 * k)
    t0 = 0.5 + ROWS_RESET_MAX_GAP_S + 0.05
    late = [ekf._rows_locked_out(_both_rows_fit(t0 + 0.1 * k), 0.3, 2.0 + 0.1 * k)
            for k in range(13)]  # fmt: skip
    # with the fits before the gap the run would span 1 s at once: judged a whole run later
    first = late.index(True)
    assert round(after / 0.1) <= first <= round(after / 0.1) + 1 and not any(late[:first])


def test_a_standing_robot_s_run_is_kept_to_its_cap_and_judged_once_it_drives():
    """A robot that does not travel ROWS_RESET_MIN_TRAVEL_M along the row keeps its run
    growing (a slowed robot needs seconds), never past ROWS_RESET_MAX_FITS, and never judged;
    once it has driven that far it is."""
    from mower_ctl.fusion import ROWS_RESET_MAX_FITS, ROWS_RESET_MIN_TRAVEL_M

    ekf = _escape_filter()
    n = ROWS_RESET_MAX_FITS + 100
    assert not any(ekf._rows_locked_out(_both_rows_fit(0.1 * k), 0.3, 5.0) for k in range(n))
    assert len(ekf._rows_refused) == ROWS_RESET_MAX_FITS
    t = 0.1 * n
    assert ekf._rows_locked_out(_both_rows_fit(t), 0.3, 5.0 + ROWS_RESET_MIN_TRAVEL_M + 0.01)


@pytest.mark.parametrize("seed", [3, 4])
def test_fits_that_repeat_their_trunks_are_not_taken_as_new(seed):
    """Fits of one orchard (orchard_row_fits: each fit's error is its trunks' own, shared with
    the next fits) under a float 0.4 m off. With the defaults a fit is weighed by its new
    trunks (``rows_reuse_max``) and a float's fixes by their correlation
    (``untrusted_correlation_s``): the sigma covers the error, within 5 cm. Taken as
    independent (``INDEPENDENT``) the filter is accurate across the lane but sure of it beyond
    what it knows: most of its lateral errors lie outside twice its own lateral sigma."""
    late = 10.0
    plain = simulate(schedule=FLOAT, extra=orchard_row_fits(seed=seed), fusion=INDEPENDENT)
    told = simulate(schedule=FLOAT, extra=orchard_row_fits(seed=seed), fusion=TOLD)

    def covered(run) -> float:
        return float(
            np.mean(np.abs(run.arr("err_lateral", late)) <= 2 * run.arr("sigma_lateral", late))
        )

    assert np.abs(plain.arr("err_lateral", late)).max() < 0.03
    assert covered(plain) < 0.8
    lat = told.arr("err_lateral", late)
    assert covered(told) >= 0.95
    assert np.abs(lat).max() < 0.05 and math.degrees(told.arr("err_yaw", late).max()) < 1.0
    c = told.ekf.counters
    assert c["rows_accepted"] > 300 and c.get("rows_rejected", 0) == 0


def test_the_defaults_weigh_fits_by_their_new_trunks_and_float_fixes_by_their_time():
    assert FusionConfig() == TOLD


def test_the_gate_still_judges_each_fit_and_fix_by_its_own_error():
    """A fit or a fix weighed as a repetition is still gated by its own covariance: a fit
    1 m off and a float jump of 3 m are refused as they are by a filter told that each is
    independent (``INDEPENDENT``)."""
    # 2 cm fits: scaled by their repetition, a fit 1 m off would pass a gate on that
    sometimes_wrong = every_tenth_wrong(row_fits())
    clean = np.abs(simulate(schedule=FLOAT, extra=row_fits(), fusion=TOLD).arr("err_lateral", 10.0))
    run = simulate(schedule=FLOAT, extra=sometimes_wrong, fusion=TOLD)
    c = run.ekf.counters
    assert c["rows_rejected"] >= 0.08 * (c["rows_accepted"] + c["rows_rejected"])
    assert np.abs(run.arr("err_lateral", 10.0)).max() < clean.max() + 0.01  # as if not there
    held = simulate(schedule=JUMP, extra=orchard_row_fits(along_sigma_m=0.03), fusion=TOLD)
    c = held.ekf.counters
    assert c["gnss_rejected"] >= 30 and c.get("gnss_reset", 0) == 0
    assert np.abs(held.arr("err_along", 10.0)).max() < 0.08


def test_a_robot_standing_still_learns_next_to_nothing_from_one_scene_again():
    """100 fits of one scene at a standstill: weighed by their new trunks (TOLD, the
    defaults) the filter's variance across the lane is about what the first fit left (the
    scene's trunks are the same each time); taken as independent, it falls a hundredfold."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import PoseEkf
    from tests.unit.test_fusion import DATUM

    b = math.radians(ROW.bearing_deg)
    across, along = np.array([-math.cos(b), math.sin(b)]), np.array([math.sin(b), math.cos(b)])

    def variances(cfg: FusionConfig, fits: int, off_m: float = 0.0) -> tuple[float, float]:
        """(across, along) after ``fits`` fits ``off_m`` off across, each with an along match."""
        ekf = PoseEkf(DATUM, cfg)
        ekf.handle(GnssHeading(0.0, ROW.bearing_deg))
        ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 5))
        s0, d0 = ROW.to_row(0.0, 0.0)
        fit = RowFit(d0 + off_m, 0.0, np.diag([0.01**2, math.radians(0.2) ** 2]),
                     10, 10, 0.05, 20.0)  # fmt: skip
        for _ in range(fits):
            ekf.handle(RowMeasurement(fit, ROW, 0.0, AlongFix(s0, 0.03, 10, 1.0)))
        P = ekf.ekf.P[:2, :2]
        return float(across @ P @ across), float(along @ P @ along)

    for off_m in (0.0, 3.0):  # 3 m: every fit refused across, its along match still taken
        weighed = np.array(variances(TOLD, 100, off_m)) / np.array(variances(TOLD, 1, off_m))
        independent = np.array(variances(INDEPENDENT, 100, off_m)) / np.array(
            variances(INDEPENDENT, 1, off_m)
        )
        assert weighed[1] > 0.8 and independent[1] < 0.02, (off_m, weighed, independent)
        if off_m == 0.0:
            assert weighed[0] > 0.8 and independent[0] < 0.02, (weighed, independent)


def test_a_float_fix_delivered_twice_or_late_adds_next_to_nothing():
    """A float fix repeated (the same epoch read twice) or older than the last one used
    is a repetition of what was fused: weighed by the correlation time (TOLD, the defaults)
    the second moves the position by under a millimetre; taken as independent, it pulls as
    far again as a new fix."""
    from mower_base.messages import GnssFix, GnssHeading
    from mower_ctl.fusion import PoseEkf
    from tests.unit.test_fusion import DATUM

    def moved_by_second(cfg: FusionConfig, second_at_s: float) -> float:
        ekf = PoseEkf(DATUM, cfg)
        ekf.handle(GnssHeading(0.0, 0.0))
        ekf.handle(GnssFix(0.0, DATUM[0], DATUM[1], DATUM[2], 5))
        off = GnssFix(1.0, DATUM[0] + 3e-6, DATUM[1], DATUM[2], 5)  # about 0.33 m north
        ekf.handle(off)
        before = ekf.pose(1.0)
        ekf.handle(dataclasses.replace(off, stamp_s=second_at_s))
        after = ekf.pose(1.0)
        return math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)

    for at_s in (1.0, 0.9):
        assert moved_by_second(TOLD, at_s) < 1e-3
        assert moved_by_second(INDEPENDENT, at_s) > 0.01


def test_the_sigma_across_the_rows_is_the_position_s_along_their_left():
    """PoseEkf.sigma_across_m: the position's variance along the rows' left (+d) direction,
    whatever their bearing; infinite before a position."""
    from mower_ctl.fusion import IX, IY, PoseEkf
    from tests.unit.test_fusion import DATUM

    ekf = PoseEkf(DATUM)
    assert ekf.sigma_across_m(30.0) == math.inf
    ekf.have_position = True
    P = ekf.ekf.P
    P[IX, IX], P[IY, IY], P[IX, IY] = 0.3**2, 0.02**2, 0.0  # sure north, unsure east
    P[IY, IX] = 0.0
    assert ekf.sigma_across_m(0.0) == pytest.approx(0.3)  # rows running north: across is east
    assert ekf.sigma_across_m(90.0) == pytest.approx(0.02)  # rows running east
    assert ekf.sigma_across_m(45.0) == pytest.approx(math.sqrt((0.3**2 + 0.02**2) / 2))

"""The row-relative fit of one scan's trunks (mower_ctl/rowfit.py, issue 20)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_ctl.config.lidar import RowFitConfig
from mower_ctl.rowfit import fit_rows, trunk_candidates

CFG = RowFitConfig()
WIDTH_M = 4.0
SPACING_M = 2.0


def lane_trunks(s_from=-10.0, s_to=30.0, missing=()):
    """Trunk centres (s, d) of both rows; ``missing``: (side, index) pairs left out."""
    out = []
    for side in (1, -1):
        for i, s in enumerate(np.arange(s_from, s_to + 1e-9, SPACING_M)):
            if (side, i) not in missing:
                out.append((s, side * WIDTH_M / 2))
    return np.array(out)


def to_vehicle(sd, s_v, d_v, psi):
    ds, dd = sd[:, 0] - s_v, sd[:, 1] - d_v
    c, s = math.cos(psi), math.sin(psi)
    return np.column_stack([c * ds + s * dd, -s * ds + c * dd])


def seen(sd, s_v=5.0, d_v=0.3, psi=0.05, noise_m=0.02, seed=0):
    xy = to_vehicle(sd, s_v, d_v, psi)
    xy += np.random.default_rng(seed).normal(0.0, noise_m, xy.shape)
    return xy[np.abs(xy[:, 0]) <= CFG.max_range_m]


def test_a_clean_lane_gives_the_offset_and_heading():
    fit = fit_rows(seen(lane_trunks()), WIDTH_M, 0.0, CFG)
    assert fit is not None
    assert fit.lateral_m == pytest.approx(0.3, abs=0.015)
    assert fit.heading_rad == pytest.approx(0.05, abs=math.radians(0.3))
    assert fit.trunks_left >= 10 and fit.trunks_right >= 10
    assert fit.lateral_sigma_m < 0.02 and math.degrees(fit.heading_sigma_rad) < 0.3


def test_the_covariance_is_honest_over_many_scans():
    """The fit's 2 sigma holds its error in about 95 % of scans (noise 3 cm, the floor)."""
    inside_d = inside_psi = 0
    n = 400
    for seed in range(n):
        fit = fit_rows(seen(lane_trunks(), noise_m=0.03, seed=seed), WIDTH_M, 0.0, CFG)
        inside_d += abs(fit.lateral_m - 0.3) <= 2 * fit.lateral_sigma_m
        inside_psi += abs(fit.heading_rad - 0.05) <= 2 * fit.heading_sigma_rad
    assert 0.90 <= inside_d / n <= 0.995 and 0.90 <= inside_psi / n <= 0.995


def test_missing_trees_widen_the_covariance_and_pull_nothing():
    full = fit_rows(seen(lane_trunks()), WIDTH_M, 0.0, CFG)
    gaps = {(1, i) for i in range(6, 12)}  # six trees missing on the left around the robot
    fit = fit_rows(seen(lane_trunks(missing=gaps)), WIDTH_M, 0.0, CFG)
    assert fit.trunks_left < full.trunks_left
    assert fit.lateral_m == pytest.approx(0.3, abs=0.02)
    assert fit.lateral_sigma_m > full.lateral_sigma_m


def test_an_obstacle_in_the_lane_is_not_a_trunk_and_one_in_a_trunk_line_pulls_nothing():
    base = seen(lane_trunks())
    ref = fit_rows(base, WIDTH_M, 0.0, CFG)
    in_lane = np.vstack([base, to_vehicle(np.array([[8.0, 0.5], [9.0, -1.0]]), 5.0, 0.3, 0.05)])
    fit = fit_rows(in_lane, WIDTH_M, 0.0, CFG)
    assert fit.trunks_left + fit.trunks_right == ref.trunks_left + ref.trunks_right
    assert fit.lateral_m == pytest.approx(ref.lateral_m, abs=1e-9)
    on_line = np.vstack([base, to_vehicle(np.array([[7.0, 2.0]]), 5.0, 0.3, 0.05)])
    assert fit_rows(on_line, WIDTH_M, 0.0, CFG).lateral_m == pytest.approx(ref.lateral_m, abs=0.005)


def test_a_person_walking_along_the_trunks_and_crowns_are_not_trunks():
    xy = seen(lane_trunks())
    person = to_vehicle(np.array([[6.0, 1.7]]), 5.0, 0.3, 0.05)  # beside the left row
    crowns = to_vehicle(np.array([[4.0, 2.0], [10.0, -2.0]]), 5.0, 0.3, 0.05)
    all_xy = np.vstack([xy, person, crowns])
    radius = np.r_[np.full(len(xy), 0.1), 0.25, 1.2, 1.2]
    is_person = np.r_[np.zeros(len(xy), bool), True, False, False]
    kept = trunk_candidates(all_xy, radius, is_person, CFG)
    assert len(kept) == len(xy)
    np.testing.assert_array_equal(kept, xy)


def test_at_the_lane_end_the_heading_is_not_guessed():
    near_end = seen(lane_trunks(s_from=-10.0, s_to=6.5), s_v=5.0)  # trunks behind, 1.5 m ahead
    fit = fit_rows(near_end, WIDTH_M, 0.0, CFG)
    mid = fit_rows(seen(lane_trunks()), WIDTH_M, 0.0, CFG)
    assert fit is not None and fit.heading_sigma_rad > mid.heading_sigma_rad
    two = seen(lane_trunks(s_from=5.0, s_to=7.0))  # the last two pairs: 2 m of spread
    assert fit_rows(two, WIDTH_M, 0.0, CFG) is None


def test_a_prior_heading_off_by_3_degrees_still_converges():
    fit = fit_rows(seen(lane_trunks(), psi=0.05), WIDTH_M, 0.05 + math.radians(3.0), CFG)
    assert fit.heading_rad == pytest.approx(0.05, abs=math.radians(0.3))
    assert fit.lateral_m == pytest.approx(0.3, abs=0.015)


def test_too_few_trunks_give_no_fit():
    assert fit_rows(np.zeros((0, 2)), WIDTH_M, 0.0, CFG) is None
    assert fit_rows(seen(lane_trunks(s_from=4.0, s_to=6.0))[:3], WIDTH_M, 0.0, CFG) is None

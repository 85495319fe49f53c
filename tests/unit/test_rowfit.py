"""The row-relative fit of one scan's trunks (mower_ctl/rowfit.py, issue 20)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_ctl.config.lidar import RowFitConfig
from mower_ctl.geo import RowFrame
from mower_ctl.rowfit import LaneTrunks, fit_rows, match_along, trunk_candidates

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


# ---------------------------------------------------------------- along the row, from the map

MAP = LaneTrunks.regular(SPACING_M, 40.0)  # trees at s = 0, 2, ..., 40 on both rows


def along(sd, s_v, prior_err_m, trunks=MAP, noise_m=0.02, seed=0):
    fit = fit_rows(seen(sd, s_v=s_v, noise_m=noise_m, seed=seed), WIDTH_M, 0.0, CFG)
    return match_along(fit, s_v + prior_err_m, trunks, CFG)


@pytest.mark.parametrize("err_m", [-0.6, -0.25, 0.0, 0.3, 0.8])
def test_the_map_s_trunks_move_a_wrong_prior_to_the_true_position(err_m):
    fix = along(lane_trunks(0.0, 40.0), 15.3, err_m)
    assert fix is not None and fix.trunks >= 8
    assert fix.s_m == pytest.approx(15.3, abs=0.03)
    assert fix.alias_m == pytest.approx(SPACING_M / 2)
    assert CFG.along_sigma_floor_m <= fix.sigma_m < 0.03


def test_the_along_sigma_is_honest_over_many_scans():
    n, inside = 300, 0
    for seed in range(n):
        fix = along(lane_trunks(0.0, 40.0), 15.3, 0.2, noise_m=0.05, seed=seed)
        inside += abs(fix.s_m - 15.3) <= 2 * fix.sigma_m
    assert inside / n >= 0.9


def test_an_error_past_half_the_spacing_aliases_and_the_fix_says_how_far_that_is():
    """The match cannot tell a tree from its neighbour: a prior 1.2 m off (spacing 2 m) lands
    on the wrong tree. ``alias_m`` is what the pose filter checks its own sigma against."""
    fix = along(lane_trunks(0.0, 40.0), 15.3, 1.2)
    assert fix.s_m == pytest.approx(15.3 + SPACING_M, abs=0.05)
    assert 1.2 > fix.alias_m


def test_missing_trees_and_a_post_in_the_trunk_line_pull_nothing():
    gaps = {(1, i) for i in range(6, 10)} | {(-1, 8)}
    sd = lane_trunks(0.0, 40.0, missing=gaps)
    post = np.array([[14.9, 2.0], [17.1, -2.0]])  # not trees: between two of them
    fix = along(np.vstack([sd, post]), 15.3, 0.4)
    assert fix.s_m == pytest.approx(15.3, abs=0.04)
    assert fix.trunks <= len(sd)


def test_a_map_with_missing_trees_is_matched_as_the_map_says():
    """The map leaves out trees 4..6 of the left row; the world has no trunk there either."""
    left = np.array([i * SPACING_M for i in range(21) if i not in (4, 5, 6)])
    right = np.arange(21) * SPACING_M
    trunks = LaneTrunks(left, right)
    sd = lane_trunks(0.0, 40.0, missing={(1, 4), (1, 5), (1, 6)})
    fix = along(sd, 9.0, -0.5, trunks=trunks)
    assert fix.s_m == pytest.approx(9.0, abs=0.03)


def test_no_map_trunk_in_sight_or_too_few_give_no_fix():
    far = LaneTrunks(np.array([100.0, 102.0]), np.array([100.0, 102.0]))
    assert along(lane_trunks(0.0, 40.0), 15.3, 0.0, trunks=far) is None
    one = LaneTrunks(np.array([16.0]), np.array([]))  # no gap: no alias distance
    assert along(lane_trunks(0.0, 40.0), 15.3, 0.0, trunks=one) is None


def test_lane_trunks_from_enu_split_by_side_of_the_frame():
    frame = RowFrame((10.0, 5.0), 30.0)
    sd = np.array([[0.0, 2.0], [2.0, 2.0], [4.0, -2.0], [0.0, -2.0]])
    xy = frame.to_enu_array(sd)
    t = LaneTrunks.from_enu(frame, xy)
    np.testing.assert_allclose(t.left_s_m, [0.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(t.right_s_m, [0.0, 4.0], atol=1e-9)
    assert t.alias_m == pytest.approx(1.0)


def test_on_an_outer_pass_the_neighbouring_rows_do_not_take_the_fit():
    """The robot 0.6 m right of the centre of a 2.8 m lane, two more rows to its right (the
    next lanes'): they outnumber the near row's trunks but are farther than a lane's width."""
    width = 2.8
    sd = []
    for d in (width / 2, -width / 2, -1.5 * width, -2.5 * width):
        sd += [(s, d) for s in np.arange(0.0, 7.0, SPACING_M)]
    xy = to_vehicle(np.array(sd), 0.3, -0.6, 0.02)
    fit = fit_rows(xy, width, 0.0, CFG)
    assert fit is not None
    assert fit.lateral_m == pytest.approx(-0.6, abs=0.01)
    assert fit.trunks_left == 4 and fit.trunks_right == 4

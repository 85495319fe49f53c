"""The mowed raster: the plan's passes cover the mowable area; a missed pass is a gap."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_ctl.config.control import MissionConfig
from mower_ctl.mission.coverage import CELL_M, MowedRaster, mowable_area, plan_sweep_xy
from mower_ctl.mission.geomap import load_map
from mower_ctl.mission.plan import lane_tracks, plan_mission
from tests.datafiles import data_file

CFG = MissionConfig()


@pytest.fixture(scope="module")
def plan():
    return plan_mission(load_map(data_file("maps", "good_block.geojson")), CFG, 0.6)


def _raster(plan, cut=CFG.cut_width_m, discs=()):
    return MowedRaster(plan, cut, mowable_area(plan, CFG.trunk_clearance_m, discs))


def test_the_plans_passes_cover_every_lane_of_rows_off_parallel_and_unequal(plan):
    r = _raster(plan)
    for xy in plan_sweep_xy(plan):
        r.sweep(xy)
    assert r.coverage_fraction >= 0.999
    assert r.largest_gap_m() <= CELL_M
    # the mowable area is the lanes' bands: about 3 lanes x 12 m x (3.0-3.2 - 2 x 0.5) m
    area = r.mowable.sum() * CELL_M**2
    assert area == pytest.approx(12.0 * (2.0 + 2.2 + 2.0), rel=0.05)


def test_a_missed_pass_leaves_a_gap_where_it_was():
    cfg = dataclasses.replace(CFG, overlap_m=0.0)
    plan = plan_mission(load_map(data_file("maps", "good_block.geojson")), cfg, 0.6)
    r = _raster(plan)
    sweeps = plan_sweep_xy(plan)
    skip = next(i for i, p in enumerate(plan.passes) if p.lane.index == 0 and p.index == 1)
    for i, xy in enumerate(sweeps):
        if i != skip:
            r.sweep(xy)
    # the neighbours' cuts leave 2 x spacing - cut between them, widest at the wider end
    tracks = lane_tracks(plan.lanes[0], cfg)
    spacing = max(tracks[1].far_d_m - tracks[0].far_d_m, tracks[1].near_d_m - tracks[0].near_d_m)
    want = 2 * spacing - cfg.cut_width_m
    assert want > 0.3
    gaps = r.gaps(0.2)
    assert len(gaps) == 1
    g = gaps[0]
    assert g.width_m == pytest.approx(want, abs=CELL_M)
    mid = np.mean(sweeps[skip], axis=0)
    line = sweeps[skip][-1] - sweeps[skip][0]
    u, w = line / np.linalg.norm(line), np.array([g.x_m, g.y_m]) - mid
    off = abs(u[0] * w[1] - u[1] * w[0])
    assert off < 0.3  # on the missed pass's line
    assert r.coverage_fraction < 0.99


def test_a_narrower_blade_than_planned_leaves_thin_strips(plan):
    r = _raster(plan, cut=CFG.cut_width_m - CFG.overlap_m - 0.15)
    for xy in plan_sweep_xy(plan):
        r.sweep(xy)
    assert 0.05 <= r.largest_gap_m() <= 0.3
    assert r.coverage_fraction < 0.95


def test_obstacle_discs_and_keepouts_are_not_mowable(plan):
    x, y = np.mean(plan_sweep_xy(plan)[3], axis=0)
    full = _raster(plan).mowable.sum()
    holed = _raster(plan, discs=((x, y, 0.5),)).mowable.sum()
    assert (full - holed) * CELL_M**2 == pytest.approx(math.pi * 0.25, rel=0.1)


def test_geojson_holds_the_mowed_area_and_the_gaps_in_wgs84(plan):
    r = _raster(plan)
    for xy in plan_sweep_xy(plan)[:-1]:
        r.sweep(xy)
    gj = r.geojson(0.0)
    kinds = [f["properties"]["kind"] for f in gj["features"]]
    assert kinds[0] == "mowed" and "gap" in kinds
    lon, lat = gj["features"][0]["geometry"]["coordinates"][0][0][0]
    assert lat == pytest.approx(36.2, abs=0.01) and lon == pytest.approx(117.1, abs=0.01)

"""The block navigator without the simulator: frames per pass, turns followed, hand-over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_base.messages import Pose2D
from mower_ctl.config import Config
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.drive import BlockNavigator
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission


def test_drive_frames_are_centred_on_each_pass_with_the_nearer_trunk_line_as_row():
    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec(row_angle_deg=(0, 1, 0, 0))), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    for p in plan.passes:
        f = p.drive_frame
        x1, y1, _ = p.end_pose()
        s, d = f.to_row(x1, y1)
        assert s == pytest.approx(p.length_m) and d == pytest.approx(0.0, abs=1e-9)
        # the outer passes: their near trunk line is clearance - edge overlap + cut / 2 away
        if p.index == 0:
            c = cfg.mission
            want = 2 * (c.trunk_clearance_m - c.edge_overlap_m + c.cut_width_m / 2)
            assert p.drive_width_m == pytest.approx(want, abs=0.02)
    nav = BlockNavigator(cfg, plan)
    assert nav.rows == plan.passes[0].drive_frame
    origin, bearing, width = nav.lane_geometry
    assert width == plan.passes[0].lane.width_m
    assert math.isclose(bearing, plan.passes[0].frame.bearing_deg)


def test_progress_counts_the_passes_done_and_the_metres_along_this_one():
    cfg = Config()
    m = map_from_geojson(block_geojson(BlockSpec()), "b")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    nav = BlockNavigator(cfg, plan)
    x, y = plan.passes[0].drive_frame.to_enu(2.0, 0.0)
    pr = nav.progress(Pose2D(0.0, x, y, 0.0))
    total = sum(p.length_m for p in plan.passes)
    assert pr.pass_index == 0 and pr.passes == len(plan.passes)
    assert pr.done_m == pytest.approx(2.0) and pr.left_m == pytest.approx(total - 2.0)
    assert np.isfinite(pr.left_m)

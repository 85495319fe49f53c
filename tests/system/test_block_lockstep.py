"""A whole block in lockstep: `mower-ctl --sim --map` through every real driver.

The block (tests/data/maps/test_block.geojson): 3 lanes of 6 m at a bearing of 30 degrees,
one missing tree, one obstacle on a pass line (test_block_obstacle.yaml). The blade is
0.8 m wide here so the block has 9 passes and the test stays short.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mower_ctl.cli import main
from mower_ctl.sim import DEFAULT_CONFIG
from tests.datafiles import data_file

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(400), pytest.mark.xdist_group(__name__)]


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    out = tmp_path_factory.mktemp("block")
    cfg = out / "sim-block.yaml"
    cfg.write_text(
        Path(DEFAULT_CONFIG).read_text(encoding="utf-8") + "mission:\n  cut_width_m: 0.8\n",
        encoding="utf-8",
    )
    summary, png = out / "summary.json", out / "block.png"
    code = main(
        [
            "--sim",
            "--map",
            str(data_file("maps", "test_block.geojson")),
            "--scenario",
            str(data_file("maps", "test_block_obstacle.yaml")),
            "--config",
            str(cfg),
            "--summary-json",
            str(summary),
            "--plot",
            str(png),
        ]
    )
    return code, json.loads(summary.read_text()), png


def test_every_pass_once_without_collision_or_fence_violation(block):
    code, s, _ = block
    assert code == 0, s["reason"]
    assert s["success"] and s["reason"] == "success"
    assert s["passes_planned"] == 9
    assert s["passes_driven"] == s["passes_planned"]
    assert s["passes_repeated"] == 0 and s["passes_skipped"] == 0
    assert s["collisions"] == [] and s["fence_violations"] == 0
    assert s["turns"] == s["passes_planned"] - 1
    assert s["handovers_misaligned"] == 0
    # the turns are followed on their curvature: pure pursuit alone was 0.12 m off, 4.4 deg
    assert s["turn_tracking_max_m"] < 0.1 and s["handover_heading_max_deg"] < 5.0
    assert s["final_state"] == "STOPPED"


def test_the_mowable_area_is_covered_and_the_obstacles_shadow_is_mowed_again(block):
    """The issue's figures: >= 98 % of the mowable area and no gap wider than 0.2 m. The
    pass with the obstacle on its line swerves round it and leaves a band beside it (97.2 %
    and two gaps of 0.35 m before touch-ups, docs/missions.md); its touch-up goes round the
    obstacle on both sides and mows it. The neighbouring passes swerve less than
    overlap_m + touch_up_min_band_m and get none."""
    _, s, _ = block
    assert s["coverage_fraction"] >= 0.98
    assert s["largest_gap_m"] < 0.2 and s["gaps"] == []
    assert s["touch_ups"] == 1 and s["touch_ups_unfit"] == 0
    # two drives of a 6 m lane (with its overrun) and two turns at most
    assert 12.0 < s["touch_up_m"] < 12.6 + 2 * 8.0


def test_turns_and_summary_keys_beside_todays(block):
    _, s, png = block
    assert 3.0 < s["turn_time_median_s"] < 60.0
    for key in ("path_length_m", "min_clearance_m", "loop", "stops", "sim_time_s"):
        assert key in s
    assert s["row_crossings"] is None
    # the touch-up passes the obstacle outside the stop zone's band, pure pursuit cutting in
    assert s["min_clearance_m"] is not None and s["min_clearance_m"] > 0.1
    assert png.stat().st_size > 10_000
    gj = json.loads(png.with_suffix(".coverage.geojson").read_text())
    assert gj["features"][0]["properties"]["kind"] == "mowed"


def test_a_map_whose_rows_end_short_of_the_real_ones_stops_at_the_first_pass_end():
    """The orchard's rows run 2 m further than the map says: the LiDAR sees trunks beyond
    the map's last trees where the first pass ends, and the robot stops with the reason."""
    from mower_ctl.config import load_config
    from mower_ctl.mission.blockgen import BlockSpec, block_geojson
    from mower_ctl.mission.geomap import map_from_geojson
    from mower_ctl.mission.plan import plan_mission
    from mower_ctl.mission_sim import BlockRun
    from mower_ctl.sim import public

    spec = BlockSpec(lanes=2, lane_width_m=2.8, row_length_m=6.0, bearing_deg=120.0)
    truth = BlockSpec(lanes=2, lane_width_m=2.8, row_length_m=8.0, bearing_deg=120.0)
    cfg = load_config(DEFAULT_CONFIG)
    m = map_from_geojson(block_geojson(spec), "short map")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    s = public(BlockRun(plan, cfg, truth=map_from_geojson(block_geojson(truth), "t")).run())
    assert not s["success"] and s["final_state"] == "STOPPED"
    assert s["reason"] == "stopped: row_end_mismatch"
    assert "beyond the map's last tree" in s["row_end_mismatch"]
    assert s["passes_driven"] == 1 and s["collisions"] == []

"""`mower-ctl mission plan`: text, JSON, the figure, exit 2 on a bad map or configuration."""

import json

from mower_base.scenario import CONFIG_DIR
from mower_ctl.cli import main
from tests.datafiles import data_file

EXAMPLE = CONFIG_DIR / "maps" / "example_block.geojson"


def test_json_names_lanes_turns_and_both_non_working_distances(capsys):
    assert main(["mission", "plan", "--map", str(EXAMPLE), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert [lane["id"] for lane in s["lanes"]] and len(s["lanes"]) == 3
    assert sorted(lane["id"] for lane in s["lanes"]) == ["R1-R2", "R2-R3", "R3-R4"]
    assert len(s["turns"]) == sum(lane["passes"] for lane in s["lanes"]) - 1
    assert {t["type"] for t in s["turns"]} <= {"u-turn", "omega", "pivot"}
    assert 0 < s["non_working_m"] < s["boustrophedon_non_working_m"]
    assert s["working_m"] > 3 * 29.0 * 6


def test_text_and_plot(tmp_path, capsys):
    png = tmp_path / "block.png"
    assert main(["mission", "plan", "--map", str(EXAMPLE), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "lanes in driving order:" in out and "boustrophedon non-working" in out
    assert png.stat().st_size > 10_000


def test_a_bad_map_exits_2_naming_the_feature(capsys):
    path = data_file("maps", "bad_rows_cross.geojson")
    assert main(["mission", "plan", "--map", str(path)]) == 2
    assert "feature 1 (row 'R2'): crosses feature 2 (row 'R3')" in capsys.readouterr().err


def test_a_missing_map_and_a_bad_configuration_exit_2(tmp_path, capsys):
    assert main(["mission", "plan", "--map", str(tmp_path / "none.geojson")]) == 2
    assert "cannot read" in capsys.readouterr().err
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mission:\n  cut_width_m: 0.2\n  overlap_m: 0.3\n", encoding="utf-8")
    assert main(["mission", "plan", "--map", str(EXAMPLE), "--config", str(cfg)]) == 2
    assert "mission.overlap_m: must be below mission.cut_width_m" in capsys.readouterr().err

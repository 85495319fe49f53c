"""The `mower-ctl plan` command: tables, JSON, plots, the random benchmark."""

import json

import numpy as np
import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.cli import main

KEYS = {
    "scenario",
    "method",
    "success",
    "reason",
    "s_total_m",
    "omega_max_deg_per_step",
    "vf",
    "min_clearance_m",
    "steps",
    "path",
}


def test_json_output(capsys):
    assert main(["plan", "--scenario", str(paper_scenario_path("paper_sim_3")), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["method"] for r in rows] == [
        "improved",
        "traditional",
        "traditional-m1",
        "improved-plus",
    ]
    for r in rows:
        assert set(r) == KEYS
        assert r["scenario"] == "paper sim 3 (boundary)"
        path = np.array(r["path"])
        assert path.shape == (r["steps"] + 1, 2)
        assert np.allclose(path[0], [0.0, 0.0])
    trad = rows[1]
    assert trad["reason"] == "boundary_collision" and trad["success"] is False and trad["vf"] == 0


def test_table_shows_papers_numbers_beside_ours(capsys):
    assert main(["plan", "--scenario", str(paper_scenario_path("paper_sim_1"))]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("traditional "))
    assert "21.72" in line and "72.80" in line and "0.0428" in line  # the paper's, beside ours
    assert "omega_max in deg per planning step" in out


def test_plot_writes_png(tmp_path, capsys):
    png = tmp_path / "f.png"
    sc = str(paper_scenario_path("paper_field_1"))
    assert main(["plan", "--scenario", sc, "--method", "improved", "--plot", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_random_benchmark_command(capsys):
    assert main(["plan", "--random", "12", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solvable"] == 12 and out["drawn"] >= 12
    for m in out["methods"]:
        assert m["runs"] == 12
        assert sum(m["reasons"].values()) == 12
        assert m["success_rate"] == m["reasons"]["success"] / 12


def test_plot_with_several_scenarios_is_refused_pointing_at_plot_dir(tmp_path, capsys):
    png = tmp_path / "f.png"
    assert main(["plan", "--paper", "--plot", str(png)]) == 2
    err = capsys.readouterr().err
    assert "--plot PNG is one scenario's figure; for 6 scenarios use --plot-dir DIR" in err
    sc = str(paper_scenario_path("paper_sim_1"))
    assert main(["plan", "--scenario", sc, "--scenario", sc, "--plot", str(png)]) == 2
    assert "for 2 scenarios use --plot-dir" in capsys.readouterr().err
    assert not png.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--random", "2", "--paper"], "--paper: not with --random"),
        (["--random", "2", "--plot", "x.png"], "--plot: not with --random"),
        (["--paper", "--params", "paper_field"], "--params: only with --random"),
        (["--paper", "--plot-dir", "d", "--plot", "x.png"], "--plot and --plot-dir: give one"),
        ([], "give --scenario FILE, --paper or --random N"),
    ],
)
def test_flag_combinations_that_would_be_ignored_are_refused(argv, message, capsys):
    assert main(["plan", *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("n", ["-3", "0"])
def test_random_needs_at_least_one_lane(n, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--random", n])
    assert exc.value.code == 2
    err = capsys.readouterr()
    assert f"argument --random: must be an integer >= 1 (got '{n}')" in err.err
    assert "nan" not in err.out

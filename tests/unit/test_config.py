"""Configuration and scenario files: typed, validated, errors that name file, key and range."""

import textwrap

import pytest

from mower_base.scenario import CONFIG_DIR, PAPER_SCENARIOS, paper_scenario_path
from mower_ctl.cli import main
from mower_ctl.config import Config, ConfigError, load_config, load_planner_sets, load_scenario
from mower_ctl.config.planner import PAPER_SETS


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_planner_yaml_states_the_papers_sets():
    assert load_planner_sets(CONFIG_DIR / "planner.yaml") == PAPER_SETS
    assert PAPER_SETS["paper_sim"].rho1 == 1.0 and PAPER_SETS["paper_field"].rho1 == 1.5


def test_every_paper_scenario_loads():
    for name in PAPER_SCENARIOS:
        sc = load_scenario(paper_scenario_path(name))
        assert sc.row.width_m == 4.0
        assert len(sc.obstacles) in (4, 6)
        assert sc.paper["improved"].success


def test_out_of_range_names_file_key_and_range(tmp_path):
    p = write(tmp_path, "sim.yaml", "planner:\n  paper_sim: {rho0_m: -2}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(e.value) == f"{p}: planner.paper_sim.rho0_m: must be >= 0.05 and <= 20 (got -2)"


def test_unknown_keys_and_wrong_types_all_reported(tmp_path):
    p = write(
        tmp_path,
        "c.yaml",
        """
        planner:
          paper_field: {k_att: fast, rho0m: 3, step_m: 2}
        nonsense: 1
        """,
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    text = str(e.value)
    k_att = "planner.paper_field.k_att: must be a number >= 0.01 and <= 1000 (got 'fast')"
    assert f"{p}: {k_att}" in text
    assert "planner.paper_field.rho0m: unknown key" in text
    assert "planner.paper_field.step_m: must be >= 0.01 and <= 1.0 (got 2)" in text
    assert f"{p}: nonsense: unknown key" in text
    assert len(e.value.problems) == 4


def test_defaults_and_partial_files(tmp_path):
    assert Config().planner["paper_field"] == PAPER_SETS["paper_field"]
    p = write(tmp_path, "c.yaml", "planner:\n  mine: {eta_rep: 5}\n")
    cfg = load_config(p)
    assert cfg.planner["mine"].eta_rep == 5.0
    assert cfg.planner["paper_sim"] == PAPER_SETS["paper_sim"]  # the defaults stay


def test_bad_yaml_and_missing_file(tmp_path):
    p = write(tmp_path, "broken.yaml", "planner: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: line \d+, column \d+ not valid YAML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "absent.yaml")


SCENARIO = """
name: t
planner: paper_sim
row: {{width_m: {width}}}
start: [0.0, 0.0]
goal: {goal}
obstacles:
  - {{at: {obstacle}}}
"""


@pytest.mark.parametrize(
    "width, goal, obstacle, expected",
    [
        (4.0, "[3.0, 0.2]", "[3.0, 0.2]", "goal: must not lie inside obstacles[0]"),
        (4.0, "[20.0, 0.0]", "[5.0, 1.95]", "obstacles[0].at: must lie inside the rows"),
        (-4.0, "[20.0, 0.0]", "[5.0, 0.0]", "row.width_m: must be >= 1.5 and <= 20 (got -4.0)"),
        (
            4.0,
            "[20.0, 0.0]",
            "[5.0, abc]",
            "obstacles[0].at[1]: must be a number >= -1000.0 and <= 1000.0 (got 'abc')",
        ),
        (4.0, "[20.0]", "[5.0, 0.0]", "goal: must be a list of 2 values"),
        (4.0, "[20.0, 0.0]", "[5.0, 0.0], walk_mps: 0.5", "obstacles[0].walk_mps: only a person"),
    ],
)
def test_bad_scenarios_give_clear_errors(tmp_path, capsys, width, goal, obstacle, expected):
    p = write(tmp_path, "s.yaml", SCENARIO.format(width=width, goal=goal, obstacle=obstacle))
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert expected in str(e.value)
    assert str(e.value).startswith(f"{p}: ")
    # the CLI prints it and exits 2, no traceback
    assert main(["plan", "--scenario", str(p)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_unknown_planner_set(tmp_path):
    p = write(tmp_path, "s.yaml", "name: t\nplanner: paper_moon\n")
    with pytest.raises(ConfigError, match="planner: must be one of paper_field, paper_sim"):
        load_scenario(p)


def test_check_config_command(tmp_path, capsys):
    good = write(tmp_path, "good.yaml", "planner:\n  paper_sim: {eta_rep: 19}\n")
    bad = write(tmp_path, "bad.yaml", "planner:\n  paper_sim: {rho0_m: -2, step_m: 0}\n")
    assert main(["check-config", str(good)]) == 0
    assert capsys.readouterr().out.strip() == "OK"
    assert main(["check-config", str(bad)]) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [
        f"{bad}: planner.paper_sim.rho0_m: must be >= 0.05 and <= 20 (got -2)",
        f"{bad}: planner.paper_sim.step_m: must be >= 0.01 and <= 1.0 (got 0)",
    ]

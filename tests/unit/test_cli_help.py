"""Help that helps (issue 17): --version with the commit, the plan table's columns explained,
no reStructuredText in any help, --random's progress on stderr, the progress line itself."""

from __future__ import annotations

import io
import json
import subprocess
from pathlib import Path

import pytest

from mower_base.cmdline import ProgressLine, plain_text
from mower_ctl import __version__
from mower_ctl.cli import PLAN_EPILOG, format_table, main, plan_scenario
from mower_ctl.config import load_scenario
from mower_ctl.version import build_commit, source_tree, version_text
from tests.unit.test_cli_run import _parsers

ROOT = Path(__file__).resolve().parents[2]


def test_version_from_the_git_work_tree(capsys):
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert len(head) == 40
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"mower-ctl {__version__}, commit {head}")
    assert out.endswith("(from the git work tree)")
    assert out == version_text()


def test_version_of_an_installed_copy_is_what_install_recorded(tmp_path):
    pkg = tmp_path / "site-packages" / "mower_ctl"
    pkg.mkdir(parents=True)
    assert source_tree(pkg) is None  # no project tree around an installed package
    build = pkg / "BUILD_COMMIT"
    assert build_commit(pkg, build) == (
        "unknown",
        "not recorded at install (the source was not a git checkout)",
    )
    build.write_text("0123456789abcdef0123456789abcdef01234567\n")
    assert build_commit(pkg, build) == (
        "0123456789abcdef0123456789abcdef01234567",
        "recorded at make install",
    )
    # the source tree's git wins over a stale recorded file
    assert source_tree(ROOT / "mower_ctl") == ROOT
    assert build_commit(ROOT / "mower_ctl", build)[1] == "from the git work tree"


@pytest.mark.parametrize("ap", _parsers(), ids=lambda ap: ap.prog)
def test_no_restructuredtext_in_any_help(ap):
    text = ap.format_help()
    assert "``" not in text and ":class:" not in text and ":func:" not in text, text


def test_plain_text():
    assert plain_text("``mower-sim``: see :class:`Rig` and :func:`~a.b`") == (
        "mower-sim: see Rig and a.b"
    )


def test_every_column_of_the_plan_table_is_explained():
    sc = load_scenario(ROOT / "config" / "scenarios" / "paper_sim_1.yaml")
    head = format_table(sc, plan_scenario(sc, ("improved",))).splitlines()[1]
    ours = head.split("|")[0].split()
    assert ours == ["method", "f", "S_total(m)", "omega_max", "VF", "reason", "clear(m)", "steps"]
    explained = {line.split()[0] for line in PLAN_EPILOG.splitlines() if line.startswith("  ")}
    assert set(ours) <= explained


def test_random_shows_progress_on_stderr_and_keeps_stdout_the_result(capsys):
    argv = ["plan", "--random", "3", "--seed", "1", "--method", "improved"]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert out.startswith("random lanes: 3 solvable of")
    assert "random lanes (3 x 1 methods): 3/3 (100 %)" in err
    assert main([*argv, "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["solvable"] == 3 and "3/3" in err


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_line_reports_at_most_once_a_period_and_at_the_end():
    clock, out = Clock(), io.StringIO()
    p = ProgressLine("lanes", out, period_s=1.0, clock=clock)
    for k in range(1, 11):
        clock.t = 0.3 * k
        p.update(k, 10)
    p.done()
    assert out.getvalue().splitlines() == [
        "lanes: 4/10 (40 %), 1 s",
        "lanes: 8/10 (80 %), 2 s",
        "lanes: 10/10 (100 %), 3 s",
    ]


def test_progress_line_on_a_terminal_rewrites_one_line():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    clock, out = Clock(), Tty()
    p = ProgressLine("x", out, period_s=0.0, clock=clock)
    p.update(1, 2)
    p.update(2, 2)
    p.done()
    assert out.getvalue() == "\rx: 1/2 (50 %), 0 s\rx: 2/2 (100 %), 0 s\n"

"""Resume after SIGKILL: a block killed mid-pass, mid-turn and just after a pass ends,
restarted each time, completes with no pass repeated or skipped.

Each run is `mower-ctl --sim --map ... --state-dir D` in its own process; the test watches
the progress record (mower_ctl/mission_progress.py) and SIGKILLs the process at the moment
it wants. The restarted simulation places the robot where the record says it stood (a robot
does not move while its power is off).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mower_ctl.cli import main
from mower_ctl.sim import DEFAULT_CONFIG
from tests.datafiles import data_file

pytestmark = pytest.mark.timeout(400)
MAP = data_file("maps", "resume_block.geojson")


def _config(tmp: Path) -> Path:
    cfg = tmp / "sim-block.yaml"
    cfg.write_text(
        Path(DEFAULT_CONFIG).read_text(encoding="utf-8") + "mission:\n  cut_width_m: 1.0\n",
        encoding="utf-8",
    )
    return cfg


def _args(cfg: Path, state: Path, summary: Path) -> list[str]:
    return ["--sim", "--map", str(MAP), "--config", str(cfg), "--state-dir", str(state),
            "--summary-json", str(summary)]  # fmt: skip


def _record(state: Path) -> dict | None:
    try:
        return json.loads((state / "mission-progress.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _kill_when(args: list[str], want, timeout_s: float = 150.0) -> dict:
    """Run until the record satisfies ``want``, SIGKILL, return that record."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "mower_ctl.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    state = Path(args[args.index("--state-dir") + 1])
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            rec = _record(state)
            if rec is not None and want(rec):
                proc.send_signal(signal.SIGKILL)
                proc.wait(10)
                return _record(state)  # what is on disk at the kill
            if proc.poll() is not None:
                pytest.fail(f"the run ended ({proc.returncode}) before the moment came")
            time.sleep(0.005)
        pytest.fail("the moment never came")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_killed_three_times_the_block_completes_with_every_pass_once(tmp_path):
    cfg, state, summary = _config(tmp_path), tmp_path / "state", tmp_path / "s.json"
    args = _args(cfg, state, summary)
    mid_pass = _kill_when(args, lambda r: r["leg"] == "pass" and r["pass"] >= 1
                          and r.get("s_m", 0) >= 2.0)  # fmt: skip
    assert mid_pass["leg"] == "pass" and 2.0 <= mid_pass["s_m"] < 6.0
    mid_turn = _kill_when(args, lambda r: r["leg"] == "turn"
                          and r.get("turn_fraction", 0) >= 0.4)  # fmt: skip
    assert mid_turn["pass"] >= mid_pass["pass"] + 1
    after = len(mid_turn["passes_done"])
    lane_end = _kill_when(args, lambda r: r["leg"] == "turn" and len(r["passes_done"]) > after)
    assert lane_end.get("turn_fraction", 0.0) < 0.4
    for rec in (mid_pass, mid_turn, lane_end):  # every record: each pass at most once
        assert len(rec["passes_done"]) == len(set(rec["passes_done"]))
    assert main(args) == 0
    s = json.loads(summary.read_text())
    assert s["success"], s["reason"]
    assert s["resumed"] and s["resumed_from"]["leg"] == "turn"
    assert s["passes_repeated"] == 0 and s["passes_skipped"] == 0
    assert s["passes_driven"] == s["passes_planned"] == 6
    assert s["first_motion_from_persisted_m"] is not None
    assert s["first_motion_from_persisted_m"] < 0.5
    assert s["collisions"] == [] and s["fence_violations"] == 0
    assert _record(state) is None  # a completed block leaves nothing to resume


def test_a_changed_map_refuses_to_resume_with_the_reason(tmp_path, capsys):
    state = tmp_path / "state"
    state.mkdir()
    rec = {"digest": "0" * 64, "leg": "pass", "pass": 1, "passes_done": [0], "s_m": 2.0}
    (state / "mission-progress.json").write_text(json.dumps(rec))
    args = _args(_config(tmp_path), state, tmp_path / "s.json")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "planned from another map or other parameters" in err
    assert "refusing to resume" in err


def test_an_abort_clears_the_progress(tmp_path):
    cfg, state, summary = _config(tmp_path), tmp_path / "state", tmp_path / "s.json"
    args = [*_args(cfg, state, summary), "--wait-start", "--command-at", "start@1",
            "--command-at", "abort@25"]  # fmt: skip
    assert main(args) == 1  # the block was not done
    s = json.loads(summary.read_text())
    assert s["reason"] == "block_not_done" and s["final_state"] == "IDLE"
    assert 1 <= s["passes_driven"] < s["passes_planned"]
    assert _record(state) is None

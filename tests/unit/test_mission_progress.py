"""The block's progress record: atomic writes off the loop's thread, the digest check."""

from __future__ import annotations

import json
import os

import pytest

from mower_base.params import ConfigError
from mower_ctl.mission_progress import (
    ProgressWriter,
    load_progress,
    progress_path,
    write_atomic,
)

REC = {"digest": "a" * 64, "leg": "pass", "pass": 2, "passes_done": [0, 1], "s_m": 3.5}


def test_write_atomic_leaves_the_record_and_no_temporary(tmp_path):
    p = progress_path(tmp_path)
    write_atomic(p, REC)
    write_atomic(p, REC | {"pass": 3})
    assert json.loads(p.read_text())["pass"] == 3
    assert os.listdir(tmp_path) == [p.name]


def test_the_writer_writes_the_newest_and_clears(tmp_path):
    w = ProgressWriter(progress_path(tmp_path / "state"))
    for k in range(200):  # never blocks: a newer record replaces a waiting one
        w.offer(REC | {"pass": k})
    w.close()
    assert load_progress(w.path, REC["digest"])["pass"] == 199
    assert 1 <= w.writes <= 200 and w.errors == 0
    w2 = ProgressWriter(w.path)
    w2.clear()
    w2.close()
    assert load_progress(w.path, REC["digest"]) is None


def test_a_record_of_another_plan_or_not_a_record_is_refused(tmp_path):
    p = progress_path(tmp_path)
    assert load_progress(p, "x") is None
    write_atomic(p, REC)
    with pytest.raises(ConfigError, match="another map or other parameters.*refusing"):
        load_progress(p, "b" * 64)
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not a block's progress record"):
        load_progress(p, REC["digest"])
    # a touch-up's discs are [x, y, r] numbers each
    good = {**REC, "leg": "turn", "touch_up": [[1.0, 2.0, 0.1]], "touch_up_others": []}
    write_atomic(p, good)
    assert load_progress(p, REC["digest"])["touch_up"] == [[1.0, 2.0, 0.1]]
    for bad in ([[1.0, 2.0]], [[1.0, "2", 0.1]], {"x": 1}, [[1.0, 2.0, True]]):
        write_atomic(p, {**good, "touch_up": bad})
        with pytest.raises(ConfigError, match="not a block's progress record"):
            load_progress(p, REC["digest"])


def test_a_writer_that_cannot_write_counts_it_and_goes_on(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    w = ProgressWriter(tmp_path / "ok" / "mission-progress.json")
    w.path = blocker / "mission-progress.json"  # its folder is a file: every write fails
    w.offer(REC)
    w.offer(REC)
    w.close()
    assert w.errors >= 1 and w.writes == 0


@pytest.mark.parametrize(
    "change",
    [
        {"leg": "swerve"},
        {"pass": "x"},
        {"pass": -1},
        {"pass": True},
        {"pass": 9},  # the plan has 5 passes
        {"leg": "turn", "pass": 0},  # no turn leads to the first pass
        {"passes_done": 3},
        {"passes_done": [0, "1"]},
        {"passes_done": [0, 7]},
        {"s_m": "a"},
        {"s_m": float("nan")},
        {"turn_fraction": "a"},
        {"pose": [1.0, 2.0]},
        {"pose": [1.0, 2.0, None]},
    ],
)
def test_a_record_whose_values_are_wrong_is_refused_by_name(tmp_path, change):
    """Each value's type and range, not only the keys (a pass beyond the plan, a passes_done
    that is not a list: a traceback later, in the navigator)."""
    p = progress_path(tmp_path)
    write_atomic(p, REC | change)
    with pytest.raises(ConfigError, match="not a block's progress record"):
        load_progress(p, REC["digest"], passes=5)
    ok = REC | {"leg": "turn", "pass": 1, "turn_fraction": 0.5, "pose": [1.0, 2.0, 0.3]}
    write_atomic(p, ok)
    assert load_progress(p, REC["digest"], passes=5) == ok

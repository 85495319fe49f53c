"""A campaign's report: the aggregate over runs' results, the worst cases' order, and the
local engine (results sorted by index, a run that raises or a worker that dies is a failed
result, never a dead campaign)."""

from __future__ import annotations

import os

from mower_ctl.campaign.engine import run_local
from mower_ctl.campaign.report import aggregate, format_text, worst_cases

CAMPAIGN = {"seed": 1, "indices": None, "fault_mix": "none=1", "config": "x.yaml"}


def result(index: int, **kw) -> dict:
    r = {
        "index": index,
        "command": f"mower-ctl campaign --seed 1 --index {index}",
        "orchard": {"fault": None},
        "success": True,
        "reason": "success",
        "error": None,
        "collisions": 0,
        "collisions_by_kind": {},
        "row_crossings": 0,
        "fence_violations": 0,
        "coverage_fraction": 0.99,
        "stops_by_reason": {"mission_complete": 1},
        "sim_time_s": 50.0,
    }
    return r | kw


RESULTS = [
    result(0),
    result(
        1,
        success=False,
        reason="collision",
        collisions=2,
        collisions_by_kind={"trunk": 1, "obstacle": 1},
        coverage_fraction=0.7,
        stops_by_reason={"intrusion": 2},
        orchard={"fault": {"kind": "person"}},
    ),
    result(2, coverage_fraction=0.95, orchard={"fault": {"kind": "person"}}),
    {"index": 3, "command": "c3", "success": False, "reason": "error", "error": "ValueError: x"},
    result(
        4,
        success=False,
        reason="stalled: PAUSED person_ahead",
        coverage_fraction=0.4,
        stops_by_reason={"person_ahead": 1},
    ),
    result(5, success=False, reason="fence_violation", fence_violations=1, row_crossings=3),
]


def test_the_aggregate_counts_every_measure_over_the_runs():
    rep = aggregate(CAMPAIGN, RESULTS)
    assert rep["orchards"] == 6 and rep["succeeded"] == 2 and rep["failed"] == 4
    assert rep["errors"] == 1
    assert rep["success_rate"] == round(2 / 6, 5)
    assert rep["collisions"] == 2 and rep["runs_with_collisions"] == 1
    assert rep["collisions_by_kind"] == {"obstacle": 1, "trunk": 1}
    assert rep["row_crossings"] == 3 and rep["runs_with_row_crossings"] == 1
    assert rep["fence_violations"] == 1 and rep["runs_with_fence_violations"] == 1
    covs = [0.99, 0.7, 0.95, 0.4, 0.99]  # the run that raised has none
    assert rep["coverage_fraction"]["min"] == 0.4
    assert rep["coverage_fraction"]["mean"] == round(sum(covs) / 5, 5)
    assert rep["coverage_fraction"]["median"] == 0.95
    assert rep["stops_by_reason"] == {"intrusion": 2, "mission_complete": 3, "person_ahead": 1}
    assert rep["end_reasons"] == {
        "collision": 1,
        "error": 1,
        "fence_violation": 1,
        "stalled: PAUSED person_ahead": 1,
        "success": 2,
    }
    assert rep["by_fault"] == {
        "none": {"runs": 3, "succeeded": 1},
        "person": {"runs": 2, "succeeded": 1},
    }
    assert rep["sim_time_s"] == 250.0
    assert [r["index"] for r in rep["results"]] == list(range(6))


def test_the_report_does_not_depend_on_the_order_results_arrive_in():
    assert aggregate(CAMPAIGN, RESULTS[::-1]) == aggregate(CAMPAIGN, RESULTS)
    assert aggregate(CAMPAIGN, RESULTS[3:] + RESULTS[:3]) == aggregate(CAMPAIGN, RESULTS)


def test_worst_cases_error_then_collisions_fence_crossings_failures_then_coverage():
    assert [w["index"] for w in worst_cases(RESULTS, 6)] == [3, 1, 5, 4, 2, 0]
    w = worst_cases(RESULTS, 2)
    assert len(w) == 2 and w[0]["command"] == "c3" and w[0]["error"] == "ValueError: x"
    assert w[1]["command"] == "mower-ctl campaign --seed 1 --index 1"


def test_the_text_names_the_totals_and_each_worst_cases_command():
    text = format_text(aggregate(CAMPAIGN, RESULTS))
    assert "success: 2/6 (33.3 %); errors 1" in text
    assert "collisions: 2 in 1 runs (obstacle 1, trunk 1)" in text
    assert "row crossings 3 in 1 runs; fence violations 1 in 1 runs" in text
    assert "stops by reason: intrusion 2, mission_complete 3, person_ahead 1" in text
    assert "orchard 3: ValueError: x\n    c3" in text
    for i in (1, 5, 4):
        assert f"    mower-ctl campaign --seed 1 --index {i}\n" in text + "\n"


def _square_or_fail(i: int) -> dict:
    """A stand-in for run_orchard: index 2 raises past any guard, index 4 kills its worker
    process (as the kernel's OOM killer would)."""
    if i == 2:
        raise RuntimeError("generator bug")
    if i == 4:
        os._exit(9)
    return {"index": i, "value": i * i, "pid": os.getpid()}


def test_the_local_pool_sorts_by_index_and_keeps_a_failing_run_and_a_dead_worker_as_results():
    seen = []
    out = run_local(_square_or_fail, [5, 0, 4, 3, 2, 1], 2, lambda d, n: seen.append((d, n)))
    assert [r["index"] for r in out] == [0, 1, 2, 3, 4, 5]
    assert [r.get("value") for r in out] == [0, 1, None, 9, None, 25]
    assert out[2]["reason"] == "error" and out[2]["error"] == "RuntimeError: generator bug"
    assert out[4]["reason"] == "error" and "worker process died" in out[4]["error"]
    assert len({r["pid"] for r in out if "pid" in r}) >= 2  # more than one process ran them
    assert seen[-1] == (6, 6) and [d for d, _ in seen] == sorted(d for d, _ in seen)

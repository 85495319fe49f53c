"""What a long simulated run keeps and what its summary allocates (issue 14, item 5).

An hour of lockstep is 180,000 ticks: the run's records must cost bytes a tick, and the
summary (the offline reference, the deviation from it) memory bounded by the controller's
window, not by the row: a 950 m row's summary took 0.56 GB for the reference in one grid and
0.3 GB for the deviation, at the end of a run (177 -> 720 MB RSS).
"""

import dataclasses
import tracemalloc

import numpy as np
import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, Trace, max_deviation_m, reference_plan
from sim_hw.columns import CHUNK_ROWS

CFG = load_config(DEFAULT_CONFIG)


def peak_bytes(fn):
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_trace_costs_26_bytes_a_tick_and_reads_as_tuples():
    rows = [
        (0.02 * k, Trace.STATES[k % len(Trace.STATES)], k % 3 == 0, 0.001 * k, 30.0 * (k % 100))
        for k in range(20_000)
    ]
    tr = Trace()
    tr.append(*rows[0])
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for row in rows[1:]:
        tr.append(*row)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown / len(rows) <= 26 + 26 * CHUNK_ROWS / len(rows)
    assert list(tr) == rows and len(tr) == len(rows)
    assert all(type(a) is type(b) for a, b in zip(next(iter(tr)), rows[0], strict=True))
    assert np.array_equal(tr.column("speed_mps"), [r[3] for r in rows])


def test_the_reference_of_a_200_m_row_is_planned_in_the_controllers_window():
    base = load_scenario(paper_scenario_path("paper_field_1"))
    sc = dataclasses.replace(
        base, goal=(199.0, 0.0), world=dataclasses.replace(base.world, row_length_m=200.0)
    )
    ref, peak = peak_bytes(lambda: reference_plan(CFG, sc))
    assert peak < 40e6  # 23 MB; one grid of the whole lane: 118 MB
    assert ref[-1] == pytest.approx([199.0, 0.0], abs=CFG.planner["paper_field"].goal_tolerance_m)
    assert np.abs(ref[ref[:, 0] > 20.0, 1]).max() < 0.05  # back on the line after the obstacles


def test_the_deviation_of_an_hour_of_ticks_from_an_1800_m_reference_is_bounded():
    s = np.arange(0.0, 1800.05, 0.1)
    ref = np.column_stack([s, np.zeros_like(s)])
    t = np.linspace(0.0, 1.0, 180_000)
    path = np.column_stack([1800.0 * t, 0.05 * np.sin(900.0 * t)])
    path[123_456, 1] = 0.31  # one excursion
    dev, peak = peak_bytes(lambda: max_deviation_m(path, ref))
    assert dev == pytest.approx(0.31)
    assert peak < 16e6 + path.nbytes  # 10 MB; in chunks of 500 points it was 0.58 GB

"""Each state change and fault is logged once, at the tick it happens, in a lockstep run
(mower_ctl/events.py): a 3 s GNSS stop between two status lines is in the output. And the
status line of that run: the mission's progress, the fix type in words, the correction age
(``-`` while no correction source is wired; --sim has its simulated caster)."""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_scenario
from mower_ctl.sim import SimRun
from sim_hw.orchard import Fault
from tests.system.test_sim_controller import CFG

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = pytest.mark.xdist_group(__name__)
EVENT = re.compile(r"event t (\d+\.\d+) s: (.*)")


@dataclass
class Run:
    r: SimRun
    summary: dict
    events: list[tuple[int, float, str]]  # (level, t, text) of each event line
    status: list[str]  # the status line (as --sim prints it) once a simulated second


class Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def run(faults=(), resets_s=(), duration_s=None) -> Run:
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    faults = tuple(Fault.parse(f) for f in faults)
    status: list[str] = []
    logger, handler = logging.getLogger("mower_ctl.app"), Collect()
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        r = SimRun(sc, CFG, faults=faults, resets_s=resets_s, duration_s=duration_s)
        tick, due = r.ctl.loop.tick, [0.0]

        def tick_and_status(now: float) -> None:  # a status line a simulated second
            tick(now)
            if now >= due[0]:
                due[0] += 1.0
                status.append(r.ctl.status_line(now))

        r.ctl.loop.tick = tick_and_status
        summary = r.run()
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    events = []
    for rec in handler.records:
        m = EVENT.fullmatch(rec.getMessage())
        if m:
            events.append((rec.levelno, float(m[1]), m[2]))
    return Run(r, summary, events, status)


@pytest.fixture(scope="module")
def gnss_stop() -> Run:
    return run(faults=("gnss-loss@10+3",))


def state_changes(r) -> list[tuple[float, str, str]]:
    """(t, from, to) of the run's trace: what the event lines must match."""
    out, prev = [], None
    for row in r.trace:
        if prev is not None and row[1] != prev:
            out.append((row[0], prev, row[1]))
        prev = row[1]
    return out


def test_a_gnss_stop_of_3_s_is_logged_as_it_happens_and_once(gnss_stop):
    r, s, ev = gnss_stop.r, gnss_stop.summary, gnss_stop.events
    assert s["success"]
    texts = [t for _, _, t in ev]
    # the receiver goes quiet at 10 s: the supervisor's fix goes stale (gnss.stale_after_s)
    (lost,) = [(lvl, t) for lvl, t, x in ev if x.startswith("fix RTK fixed -> no fix")]
    assert lost[0] == logging.WARNING
    assert 10.0 < lost[1] <= 10.0 + CFG.gnss.stale_after_s + 0.1
    # then GNSS lost pauses it, after safety.gnss_no_fix_stop_s without a used fix
    (paused,) = [(lvl, t) for lvl, t, x in ev if x == "RUNNING -> PAUSED; +gnss_lost"]
    assert paused[0] == logging.WARNING
    assert 10.0 + CFG.safety.gnss_no_fix_stop_s - 0.2 < paused[1] < 13.1
    (back,) = [t for _, t, x in ev if x.startswith("fix no fix -> RTK fixed")]
    assert 13.0 < back < 13.5
    assert texts.count("PAUSED -> RUNNING") == 1
    # every state change the run's trace holds is one event line at its tick (the trace
    # begins at the first RUNNING tick), and no line comes twice
    t0 = next(iter(r.trace))[0]
    lines = [(round(t, 2), x.split(";")[0]) for _, t, x in ev if t > t0 + 0.005]
    changes = [(round(t, 2), f"{a} -> {b}") for t, a, b in state_changes(r)]
    assert [x for x in lines if not x[1].startswith("fix ")] == changes
    assert len(changes) == 4 and len(texts) == len(set(texts))


def test_a_drive_fault_is_an_error_line_at_its_tick():
    run_ = run(faults=("drive-fault@8",), resets_s=(12.0,), duration_s=14.0)
    s, ev = run_.summary, run_.events
    faults = [(lvl, t, x) for lvl, t, x in ev if "-> FAULT" in x]
    assert len(faults) == 1
    lvl, t, text = faults[0]
    assert lvl == logging.ERROR and 8.0 <= t < 8.5
    assert "+drive_fault" in text
    assert len(s["drive_faults"]) == 1
    (reset,) = [t for _, t, x in ev if x.startswith("FAULT -> ")]
    assert 12.0 <= reset < 13.0


LINE = re.compile(
    r"t +(?P<t>\d+\.\d+) (?P<state>[A-Z]+).* pass (?P<i>\d+)/(?P<n>\d+) +(?P<done>\d+\.\d) m done"
    r" +(?P<left>\d+\.\d) m left .* fix (?P<fix>[A-Za-z ]+?) corrections (?P<corr>-|\d+\.\d s)"
    r" nearest"
)


def test_the_status_line_shows_progress_fix_type_and_correction_age(gnss_stop):
    lines = gnss_stop.status  # Controller.status_line: the vehicle logs it once a second
    parsed = [m.groupdict() for m in map(LINE.match, lines) if m]
    assert len(parsed) == len(lines) >= 40, lines[:3]
    total = 20.0  # paper_field_1's one pass, (0, 0) to (20, 0)
    for p in parsed:
        assert (p["i"], p["n"]) == ("1", "1")
        assert abs(float(p["done"]) + float(p["left"]) - total) <= 0.11
    # the simulated caster sends corrections once a second from the start: their age
    ages = [float(p["corr"].split()[0]) for p in parsed if p["corr"] != "-"]
    assert len(ages) >= len(parsed) - 2 and max(ages) < 2.0
    done = [float(p["done"]) for p in parsed]
    assert done == sorted(done) and done[0] < 1.0 and done[-1] > 18.0
    fixes = {p["fix"] for p in parsed}
    assert "RTK fixed" in fixes and all("gga" not in line for line in lines)
    # while the receiver is silent the supervisor has no fix, and the line says so
    silent = [p["fix"] for p in parsed if 10.6 < float(p["t"]) < 12.9]
    assert silent and set(silent) == {"no fix"}

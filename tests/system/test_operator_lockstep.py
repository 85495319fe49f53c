"""The operator's commands through the whole controller in lockstep (no broker): the robot
waits IDLE for a start, pauses and resumes, stops and aborts to IDLE, and a reset is refused
while its cause lasts. The commands enter as they do from the network: offered to the
controller's inbox between ticks (SimRun's schedule), taken at the next tick's start."""

from __future__ import annotations

import math

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public
from sim_hw.orchard import Fault

pytestmark = pytest.mark.timeout(300)
CFG = load_config(DEFAULT_CONFIG)
SC = load_scenario(paper_scenario_path("paper_field_1"))
CRUISE = CFG.control.cruise_mps
# the controlled stop: the drives' ramp from cruise speed, plus a tick and the filter's lag
STOP_BOUND_S = CRUISE / CFG.drives.decel_mps2 + 0.5
RPM = CFG.drives.blade.rpm


def sim(commands, faults=(), duration_s=None):
    r = SimRun(
        SC,
        CFG,
        wait_start=True,
        commands=tuple(commands),
        faults=tuple(Fault.parse(f) for f in faults),
        duration_s=duration_s,
    )
    return r, r.run()


def rows_between(r, t0, t1):
    return [row for row in r.trace if t0 <= row[0] <= t1]


def stopped_by(r, t_cmd):
    """The first time after ``t_cmd`` the true speed is below 1 cm/s."""
    return next(t for t, _, _, v, _ in r.trace if t > t_cmd and abs(v) < 0.01)


def test_without_a_start_nothing_moves():
    r, s = sim([], duration_s=12.0)
    states = {st for _, st, _, _, _ in r.trace}
    assert states == {"IDLE"}, states
    assert max(abs(v) for *_, v, _ in r.trace) < 1e-3
    assert max(abs(rpm) for *_, rpm in r.trace) < 1.0  # the blade never turned
    assert s["path_length_m"] < 0.01 and not s["success"]
    # the drives are up and holding at zero speed (not disabled)
    assert all(n["cia402"] == "OPERATION_ENABLED" for n in s["drive_states"].values())


def test_start_pause_resume_completes_the_row():
    r, s = sim([(2.0, "start"), (8.0, "pause"), (14.0, "resume")])
    assert s["success"], public(s)
    assert [x.accepted for x in r.results] == [True, True, True]
    assert [x.command for x in r.results] == ["start", "pause", "resume"]
    # the pause: a controlled stop within its bound, blade off, held while everything is fine
    t_stop = stopped_by(r, 8.0)
    assert t_stop - 8.0 <= STOP_BOUND_S
    held = rows_between(r, t_stop, 14.0)
    assert {st for _, st, *_ in held} == {"PAUSED"}
    assert max(abs(v) for *_, v, _ in held) < 0.01
    assert all(not blade for _, _, blade, _, _ in held)
    assert all(abs(rpm) < 0.05 * RPM for *_, rpm in rows_between(r, 10.0, 14.0))  # spun down
    # before the pause it mowed at cruise; after resume it runs again and mows to the end
    assert max(v for *_, v, _ in rows_between(r, 5.0, 8.0)) == pytest.approx(CRUISE, abs=0.05)
    assert any(st == "RUNNING" and blade for _, st, blade, _, _ in rows_between(r, 15.0, 20.0))
    assert [x["reason"] for x in s["stops"]] == ["operator_pause", "mission_complete"]
    assert s["final_state"] == "IDLE"  # a completed mission waits for the next start


def test_stop_keeps_the_progress_and_abort_ends_the_mission():
    r, s = sim([(2.0, "start"), (8.0, "stop"), (11.0, "start"), (16.0, "abort"), (19.0, "start")])
    assert [x.accepted for x in r.results] == [True] * 5, [x.reason for x in r.results]
    for t_cmd in (8.0, 16.0):
        t_stop = stopped_by(r, t_cmd)
        assert t_stop - t_cmd <= STOP_BOUND_S
        after = rows_between(r, t_stop + 0.2, t_cmd + 2.9)
        assert {st for _, st, *_ in after} == {"IDLE"}
        assert all(not blade for _, _, blade, _, _ in after)
    assert [x["reason"] for x in s["stops"]][:2] == ["operator_stop", "operator_abort"]
    assert s["success"], public(s)  # begun again after the abort, and completed


def test_a_reset_is_refused_while_the_cause_lasts_then_clears_to_idle():
    # the drive's over-current lasts 6 s from 6 s: a reset at 8 s is refused, at 14 s it clears
    r, s = sim(
        [(2.0, "start"), (8.0, "reset"), (14.0, "reset"), (16.0, "start")],
        faults=["drive-fault@6+6"],
    )
    words = [(x.command, x.accepted) for x in r.results]
    assert words == [("start", True), ("reset", False), ("reset", True), ("start", True)]
    refused = r.results[1]
    assert refused.reason.startswith("fault remains: drive node 1")
    assert refused.t_s == pytest.approx(8.0 + 2.0, abs=0.1)  # it waited for the drives
    assert r.results[2].reason == "fault cleared"
    cleared_at = r.results[2].t_s
    assert {st for _, st, *_ in rows_between(r, cleared_at + 0.1, 16.0)} == {"IDLE"}
    assert s["success"], public(s)
    assert not math.isnan(s["sim_time_s"])

"""Event lines (mower_ctl/events.py): one line at the tick something changes, its level by
how bad the change is, nothing when nothing changed."""

from __future__ import annotations

import logging

from mower_ctl.events import EventLog, fix_type
from mower_ctl.safety import Decision, Reason, State


def decision(state: State, *reasons: Reason, detail: tuple[str, ...] = ()) -> Decision:
    return Decision(state, 1.0, tuple(reasons), True, detail)


def test_each_change_is_one_line_once_with_its_level():
    ev = EventLog()
    assert ev.update(0.0, decision(State.INIT, Reason.INIT), None) is None  # the first tick
    assert ev.update(0.1, decision(State.IDLE), 4) == (
        logging.INFO,
        "event t 0.10 s: INIT -> IDLE; -init",
    )
    assert ev.update(0.2, decision(State.IDLE), 4) is None  # nothing changed
    assert ev.update(0.3, decision(State.RUNNING), 4) == (
        logging.INFO,
        "event t 0.30 s: IDLE -> RUNNING",
    )
    assert ev.update(10.4, decision(State.RUNNING), 0) == (
        logging.WARNING,
        "event t 10.40 s: fix RTK fixed -> no fix",
    )
    assert ev.update(12.9, decision(State.PAUSED, Reason.GNSS_LOST), 0) == (
        logging.WARNING,
        "event t 12.90 s: RUNNING -> PAUSED; +gnss_lost",
    )
    assert ev.update(13.0, decision(State.PAUSED), 4) == (
        logging.INFO,
        "event t 13.00 s: fix no fix -> RTK fixed; -gnss_lost",
    )
    assert ev.update(13.1, decision(State.PAUSED), None) is None  # no fix news: unchanged


def test_a_fault_is_an_error_and_an_operators_word_is_no_problem():
    ev = EventLog()
    ev.update(0.0, decision(State.RUNNING), 4)
    level, text = ev.update(
        8.0, decision(State.FAULT, Reason.DRIVE_FAULT, detail=("node 1: over-current",)), 4
    )
    assert level == logging.ERROR
    assert text == "event t 8.00 s: RUNNING -> FAULT; +drive_fault (node 1: over-current)"
    ev = EventLog()
    ev.update(0.0, decision(State.RUNNING), 4)
    assert ev.update(5.0, decision(State.PAUSED, Reason.OPERATOR_PAUSE), 4)[0] == logging.INFO
    assert ev.update(6.0, decision(State.PAUSED, Reason.OPERATOR_PAUSE), 5)[0] == logging.WARNING
    assert ev.update(7.0, decision(State.PAUSED, Reason.OPERATOR_PAUSE), 4)[0] == logging.INFO


def test_fix_types_in_words():
    assert [fix_type(q) for q in (None, 0, 1, 2, 4, 5, 9)] == [
        "-",
        "no fix",
        "GPS",
        "DGPS",
        "RTK fixed",
        "RTK float",
        "quality 9",
    ]

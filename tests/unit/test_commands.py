"""Operator commands: parsing from the network, the inbox, and the supervisor's answers."""

from __future__ import annotations

import json
import threading

import pytest

from mower_ctl.commands import (
    MAX_PAYLOAD_BYTES,
    Command,
    CommandInbox,
    CommandRequest,
    CommandResult,
    parse_command,
)
from mower_ctl.config.control import SafetyConfig
from mower_ctl.safety import Reason, State, Supervisor
from tests.unit.test_loop_control_safety import inputs

WORDS = "start, pause, resume, abort, reset, stop, mark"  # as the refusal names them, in order


def test_a_well_formed_command_is_parsed_with_its_id_and_source():
    r = parse_command(b'{"id": "a1", "command": "pause"}', source="alice", now_s=3.5)
    assert r == CommandRequest(Command.PAUSE, "a1", "alice", 3.5)
    r = parse_command(b'{"id": 17, "command": "start"}')
    assert isinstance(r, CommandRequest) and r.id == "17" and r.command is Command.START
    assert parse_command(b'{"command": "stop"}').id is None


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"pause", "not JSON: Expecting value at character 0"),
        (b"\xff\xfe", "not UTF-8: invalid start byte at byte 0"),
        (b'["pause"]', "a JSON object is expected (got list)"),
        (b'{"id": "x"}', f"command: one of {WORDS} (got nothing)"),
        (b'{"command": 3}', f"command: one of {WORDS} (got int)"),
        (b'{"command": "dance"}', f"command: one of {WORDS}"),
        (b'{"comand": "stop", "command": "stop"}', "unknown key 'comand' (keys: id, command)"),
        (b'{"id": true, "command": "stop"}', "id: a string or an integer (got bool)"),
        (b'{"id": [1], "command": "stop"}', "id: a string or an integer (got list)"),
        (json.dumps({"id": "x" * 65, "command": "stop"}).encode(), "id: at most 64 characters"),
        (b" " * (MAX_PAYLOAD_BYTES + 1), f"payload of {MAX_PAYLOAD_BYTES + 1} bytes"),
        (b"[" * 5000 + b"]" * 5000, "payload of 10000 bytes"),
    ],
)
def test_a_malformed_command_is_refused_with_what_is_wrong(payload, reason):
    r = parse_command(payload, now_s=1.0)
    assert isinstance(r, CommandResult) and not r.accepted
    assert r.reason.startswith(reason), r.reason
    assert r.t_s == 1.0


def test_a_refusal_keeps_the_id_it_could_read():
    r = parse_command(b'{"id": "q7", "command": "dance"}')
    assert isinstance(r, CommandResult) and (r.id, r.command) == ("q7", "dance")
    assert r.as_dict()["accepted"] is False


def test_the_inbox_is_bounded_and_refuses_rather_than_drops():
    box = CommandInbox(capacity=3)
    reqs = [CommandRequest(Command.PAUSE, str(i)) for i in range(5)]
    assert [box.offer(r) for r in reqs] == [True, True, True, False, False]
    assert (box.offered, box.refused_full) == (5, 2)
    assert [r.id for r in box.take()] == ["0", "1", "2"]  # in order, all at once
    assert box.take() == ()
    assert box.offer(reqs[3])


def test_the_inbox_takes_from_another_thread_without_losing_any():
    box = CommandInbox(capacity=100_000)
    n = 20_000

    def send() -> None:
        for i in range(n):
            assert box.offer(CommandRequest(Command.STOP, str(i)))

    t = threading.Thread(target=send)
    t.start()
    got: list[str] = []
    while t.is_alive() or len(got) < n:
        got.extend(r.id for r in box.take())
    t.join()
    assert got == [str(i) for i in range(n)]


# ------------------------------------------------------------------ the supervisor's answers


def idle() -> Supervisor:
    sup = Supervisor(SafetyConfig())
    assert sup.update(inputs(0.0)).state is State.INIT or sup.state is State.IDLE
    assert sup.state is State.IDLE
    return sup


def test_nothing_moves_without_a_start():
    sup = Supervisor(SafetyConfig())
    assert sup.command("start") == (False, "not ready: the drives are not enabled yet")
    for k in range(500):  # 10 s IDLE, every input fresh
        d = sup.update(inputs(k * 0.02, standing=True))
        assert d.state is State.IDLE and d.speed_scale == 0.0 and not d.blade_on
    assert sup.command("start") == (True, "starting the mission")
    d = sup.update(inputs(10.02))
    assert d.state is State.RUNNING and d.blade_on


def test_start_is_refused_with_the_reason_that_holds_it():
    sup = idle()
    sup.update(inputs(1.0, lidar_last_s=0.5))  # the LiDAR stale in IDLE
    assert sup.state is State.IDLE and sup.last.reasons == (Reason.LIDAR_STALE,)
    assert sup.command("start") == (False, "not ready: lidar_stale")
    sup.update(inputs(1.0, drive_faults=("drive node 1: fault (EMCY 0x2310 over-current)",)))
    ok, why = sup.command("start")
    assert not ok
    assert why == "fault latched: drive node 1: fault (EMCY 0x2310 over-current) (reset first)"


def test_pause_holds_until_resume_and_keeps_the_blade_off():
    sup = idle()
    sup.command("start")
    assert sup.update(inputs(0.1)).state is State.RUNNING
    assert sup.command("pause")[0]
    assert sup.command("pause") == (False, "already paused by an operator")
    for k in range(200):  # every input fresh: still held
        d = sup.update(inputs(0.2 + 0.02 * k))
        assert d.state is State.PAUSED and not d.blade_on
        assert d.reasons == (Reason.OPERATOR_PAUSE,)
    assert sup.command("resume")[0]
    assert sup.command("resume") == (False, "not paused by an operator (PAUSED)")
    sup.update(inputs(5.0))  # clear from now: resume_delay_s later it runs
    assert sup.update(inputs(5.0 + SafetyConfig().resume_delay_s)).state is State.RUNNING
    assert [s.reason for s in sup.stops] == ["operator_pause"]


def test_a_pause_over_a_hazard_outlasts_it():
    sup = idle()
    sup.command("start")
    sup.update(inputs(0.1))
    assert sup.update(inputs(1.0, lidar_last_s=0.5)).state is State.PAUSED  # the hazard
    assert sup.command("start") == (False, "paused by lidar_stale: it resumes by itself once clear")
    assert sup.command("pause")[0]  # the operator holds it as well
    d = sup.update(inputs(2.0, lidar_last_s=0.5))
    assert d.reasons == (Reason.LIDAR_STALE, Reason.OPERATOR_PAUSE)
    for t in (3.0, 10.0):  # the hazard gone: held
        assert sup.update(inputs(t)).state is State.PAUSED
    assert sup.command("start") == (True, "resuming (held by an operator)")  # start = resume
    sup.update(inputs(11.0))
    assert sup.update(inputs(12.5)).state is State.RUNNING


@pytest.mark.parametrize("word", ["stop", "abort"])
def test_stop_and_abort_end_in_idle_once_the_vehicle_stands(word):
    sup = idle()
    sup.command("start")
    sup.update(inputs(0.1))
    ok, why = sup.command(word)
    assert ok and why.startswith("controlled stop, then IDLE")
    assert sup.command(word) == (False, "already stopping")
    assert sup.command("start") == (False, "stopping: start again once IDLE")
    for t in (0.2, 0.4, 0.6):
        d = sup.update(inputs(t, standing=False))
        assert d.state is State.STOPPING and d.speed_scale == 0.0 and not d.blade_on
        assert d.reasons == ("operator_" + word,)
    assert sup.update(inputs(0.8, standing=True)).state is State.IDLE
    assert sup.update(inputs(1.0)).state is State.IDLE  # and stays there
    assert sup.command("start") == (True, "starting the mission")
    assert sup.update(inputs(1.1)).state is State.RUNNING


def test_a_run_ending_stop_outranks_commands():
    sup = idle()
    sup.command("start")
    sup.update(inputs(0.1))
    sup.request_stop("sigterm")
    assert sup.command("start") == (False, "the run is ending (sigterm)")
    assert sup.command("pause") == (False, "the run is ending (sigterm)")
    assert sup.update(inputs(0.2, standing=True)).state is State.STOPPING  # not IDLE


def test_commands_refused_in_states_they_do_not_fit():
    sup = idle()
    assert sup.command("pause") == (False, "nothing to pause (IDLE)")
    assert sup.command("resume") == (False, "not paused by an operator (IDLE)")
    assert sup.command("stop") == (False, "not moving (IDLE)")
    assert sup.command("abort") == (True, "the mission ended (IDLE)")
    sup.command("start")
    sup.update(inputs(0.1))
    assert sup.command("start") == (False, "already running")

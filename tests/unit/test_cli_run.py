"""The command line of a run (issue 14): refused values and flags, exit codes, help texts.

Everything here is refused before any device opens (argparse exits 2 with its message).
"""

from __future__ import annotations

import argparse

import pytest

from mower_ctl.cli import RUN_EPILOG, SIM_ONLY, build_parser, build_run_parser, main
from mower_ctl.sim import exit_code
from sim_hw.cli import build_parser as build_sim_parser
from sim_hw.orchard import FAULT_KINDS, PERSON_STAY_S, Fault


def usage_error(argv, capsys) -> str:
    """Run ``main(argv)``: it must exit 2 (argparse's usage error); its stderr."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize(
    ("flag", "value", "allowed"),
    [
        ("--duration", "nan", "> 0"),
        ("--duration", "-5", "> 0"),
        ("--duration", "0", "> 0"),
        ("--duration", "inf", "> 0"),
        ("--speedup", "nan", "> 0"),
        ("--speedup", "-1", "> 0"),
        ("--reset-at", "-1", ">= 0"),
        ("--reset-at", "nan", ">= 0"),
        ("--reset-at", "soon", ">= 0"),
    ],
)
def test_a_number_out_of_its_range_is_refused_naming_the_flag_and_the_range(
    flag, value, allowed, capsys
):
    err = usage_error(["--sim", flag, value], capsys)
    assert f"argument {flag}: must be a finite number {allowed} (got '{value}')" in err


def test_numbers_in_range_reach_the_run_arguments():
    ap = build_run_parser()
    a = ap.parse_args(["--sim", "--duration", "7.5", "--speedup", "2", "--reset-at", "0"])
    assert (a.duration, a.speedup, a.reset_at) == (7.5, 2.0, [0.0])


@pytest.mark.parametrize(
    "text",
    [
        "drive-fault@nan",
        "drive-fault@inf",
        "drive-fault@-1",
        "drive-fault@1e3",
        "drive-fault@1.2.3",
        "drive-fault@.",
        "drive-fault@8+",
        "drive-fault@8+0",
        "drive-fault@8+nan",
        "drive-fault@8+-2",
        "drive-fault@" + "9" * 400,  # finite as digits, inf as a float
        "meteor@3",
        "drive-fault",
    ],
)
def test_a_bad_fault_is_refused_with_exit_2_naming_fault(text, capsys):
    with pytest.raises(ValueError, match="--fault"):
        Fault.parse(text)
    assert main(["--sim", "--fault", text]) == 2
    assert f"--fault {text!r}" in capsys.readouterr().err


def test_fault_durations():
    assert Fault.parse("drive-heartbeat@8+2") == Fault("drive-heartbeat", 8.0, 2.0)
    assert Fault.parse("drive-fault@8.5+.5") == Fault("drive-fault", 8.5, 0.5)
    assert Fault.parse("drive-fault@8").duration_s == 0.0  # a trip
    assert Fault.parse("person@3").duration_s == PERSON_STAY_S
    assert Fault.parse("drive-heartbeat@8").duration_s > 1e6  # to the end of the run
    assert Fault.parse("lidar-silence@0").t_s == 0.0


@pytest.mark.parametrize(
    "argv",
    [
        ["--realtime"],
        ["--lockstep"],
        ["--fault", "person@3"],
        ["--speedup", "2"],
        ["--duration", "5"],
        ["--plot", "x.png"],
        ["--summary-json", "x.json"],
        ["--reset-at", "3"],
        ["--scenario", "s.yaml"],
        ["--rig", "r.yaml"],
    ],
)
def test_simulation_flags_without_sim_are_refused_naming_sim(argv, capsys):
    err = usage_error(["--config", "config/hil.yaml", *argv], capsys)
    assert f"{argv[0]}: simulation only, add --sim" in err


def test_every_flag_but_config_and_sim_is_a_simulation_flag():
    # a flag added to the run parser later must be refused without --sim, or say why not
    dests = {a.dest for a in build_run_parser()._actions if a.option_strings}
    # the vehicle's too: the configuration file and the operator link's overrides; --version
    # prints and exits before anything runs
    assert dests - {"help", "version", "config", "sim", "broker", "robot_id"} == set(SIM_ONLY)


@pytest.mark.parametrize(
    "argv",
    [
        ["--bogus"],
        ["--sim", "--realtime", "--lockstep"],
        ["--sim", "--realtime", "--speedup", "2"],
        ["--sim", "--duration"],
        ["plan", "--method", "best"],
        ["plan", "--random", "-3"],
        ["plan", "--random", "2.5"],
        ["check-config"],
    ],
)
def test_usage_errors_exit_2(argv, capsys):
    err = usage_error(argv, capsys)
    assert "error:" in err


def _summary(**kw) -> dict:
    s = {
        "success": False,
        "final_state": "RUNNING",
        "collisions": [],
        "row_crossings": 0,
        "stop_signal": None,
    }
    s.update(kw)
    return s


@pytest.mark.parametrize(
    ("summary", "code"),
    [
        (_summary(success=True, final_state="STOPPED"), 0),
        (_summary(final_state="STOPPED", stop_signal="sigterm"), 0),  # controlled stop
        (_summary(final_state="STOPPED", stop_signal="sigint"), 0),
        (_summary(), 1),  # the duration ran out short of the goal
        (_summary(final_state="FAULT"), 1),
        (_summary(final_state="FAULT", stop_signal="sigterm"), 1),  # SIGTERM in FAULT
        (_summary(success=True, final_state="FAULT"), 1),  # at the goal, but latched
        (_summary(final_state="STOPPED", stop_signal="sigterm", collisions=[{}]), 1),
        (_summary(final_state="STOPPED", stop_signal="sigterm", row_crossings=1), 1),
        (_summary(final_state="STOPPING", stop_signal="sigterm"), 1),  # never came to rest
        (_summary(final_state="STOPPED"), 1),  # stopped short of the goal, no one asked
    ],
)
def test_exit_code_of_a_sim_run(summary, code):
    assert exit_code(summary) == code


def _subparsers(ap: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The subcommands of ``ap`` and theirs (mower-ctl site record-row-end), depth first."""
    out = []
    for a in ap._actions:
        if isinstance(a, argparse._SubParsersAction):
            for p in a.choices.values():
                out += [p, *_subparsers(p)]
    return out


def _parsers() -> list[argparse.ArgumentParser]:
    return [build_run_parser(), *_subparsers(build_parser()), build_sim_parser()]


@pytest.mark.parametrize("ap", _parsers(), ids=lambda ap: ap.prog)
def test_help_has_a_text_for_every_flag_and_lists_the_exit_codes(ap):
    for action in ap._actions:
        if not isinstance(action, argparse._SubParsersAction):
            assert action.help, f"{ap.prog}: {action.option_strings or action.dest} has no help"
    text = ap.format_help()
    assert "exit codes:" in text
    for code in ("0 ", "2 "):
        assert f"\n  {code}" in text, text


def test_the_help_names_every_fault_kind():
    for kind in FAULT_KINDS:
        assert kind in RUN_EPILOG

"""mower-ctl command line.

mower-ctl [--config FILE]                          the controller on the vehicle
mower-ctl --sim [simulation flags]                 the controller against sim_hw
mower-ctl plan --scenario FILE [--method NAME|all] [--json] [--plot PNG]
mower-ctl plan --paper [--plot-dir DIR]            all six paper scenarios
mower-ctl plan --random N --seed S [--params NAME] the randomized benchmark
mower-ctl check-config [--vehicle] FILE|-          OK, or every error (exit 0 or 2)
mower-ctl config --dump [FILE]                     every key: value, unit, range, default, doc
mower-ctl config --schema                          JSON Schema of the configuration files
mower-ctl site record-row-end [--config FILE]      a point from the averaged RTK fix
mower-ctl web [--config FILE] [--bind IP] [--port N]  the operator's page (docs/operator.md)
mower-ctl record info|export FILE ...              a recording: what it holds, its raw streams
mower-ctl replay FILE [--from T] [--until T] [--set KEY=VALUE] [--json]
                                                   a recording through the loop again
mower-ctl campaign --orchards N --seed S [--workers K] [--fault-mix MIX] [--scheduler ADDR]
                   [--json] [--out DIR]            closed-loop runs over generated orchards

Exit codes (mower_base.cmdline): 0 success, 1 the run failed, 2 bad usage or
configuration, 141 stdout closed early (``| head``). The epilogs of the parsers say what
each means for each command; README.md has the same table.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mower_base.cmdline import (
    EXIT_BAD_USAGE,
    EXIT_RUN_FAILED,
    ProgressLine,
    add_command,
    number_in,
    run_command,
)
from mower_base.journal import configure_logging
from mower_base.messages import PlanResult
from mower_base.params import STDIN
from mower_base.params_doc import dump, json_schema
from mower_base.rtproc import keep_freed_memory
from mower_base.scenario import PAPER_SCENARIOS, paper_scenario_path
from mower_ctl.commands import COMMAND_WORDS
from mower_ctl.config import (
    Config,
    ConfigError,
    Scenario,
    load_config,
    load_planner_sets,
    load_scenario,
)
from mower_ctl.config.operator import BrokerUrl, parse_broker_url
from mower_ctl.planning.apf import METHODS, plan

log = logging.getLogger(__name__)

RUN_EPILOG = """\
faults (--fault KIND@T[+D]: at T s of simulated time, for D s):
  lidar-silence, lidar-blind, lidar-flood, gnss-loss, rtk-float, gnss-jump,
  gnss-implausible, imu-silence
                   last to the end, or D s (lidar-blind: packets go on, every return
                   zero; lidar-flood: every packet 10 times from the sensor's address;
                   gnss-implausible: RTK fixed with impossible altitude, speed, ...)
  drive-heartbeat  the first drive neither sends nor answers; with +D, back after D s
  drive-fault      over-current on the first drive: a trip (a reset clears it); with +D its
                   cause lasts D s and a reset before then is refused
  person           steps in 2 m ahead, walks away after D s (default 10 s)
  A drive fault latches FAULT until --reset-at T (the vehicle: SIGUSR1).

exit codes:
  0    --sim: the goal was reached with no collision, no row crossing and no fault left
       latched; or SIGTERM/SIGINT ended the run in a controlled stop (drives disabled).
       On the vehicle: a controlled stop (mission complete, SIGTERM/SIGINT).
  1    the run failed. --sim: a collision, a row crossing, a fault still latched at the
       end, or the goal not reached when --duration ran out. On the vehicle: the run
       ended in FAULT, or a device could not open (no SocketCAN, no serial port).
  2    bad usage or configuration (nothing was opened).
  141  stdout was closed early (| head): ends quietly, as a tool killed by SIGPIPE.
"""
PLAN_EPILOG = """\
the table's columns (docs/planner.md, eq. 9-13; "paper ..." are the paper's Tables 1-6):
  method       the planner: improved, traditional, traditional-m1, ..., improved-plus
  f            f_success: 1 if the rollout reached the goal (eq. 9), else 0
  S_total(m)   the path's length (eq. 10)
  omega_max    the largest heading change between two planning steps, degrees per step
               (eq. 11-12)
  VF           the value function f * (0.9 / S_total + 0.1 / omega_max): higher is better
               (eq. 13)
  reason       how the rollout ended: success, collision, boundary_collision,
               local_minimum, max_steps
  clear(m)     the smallest distance from the path to an obstacle's centre
  steps        planning steps of the rollout
--random prints, per method, the share of lanes that succeeded, the count of each failure
reason, and the mean S_total and omega_max; its progress goes to stderr.

exit codes:
  0    planned and printed (a method that misses the goal is a result, not an error)
  2    bad usage or a bad scenario / planner file
  141  stdout was closed early (| head): ends quietly, as a tool killed by SIGPIPE
"""
CHECK_EPILOG = """\
Any file: no value may still be the placeholder CHANGEME (each key left is named).
--vehicle: the rules of the vehicle entry (mower-ctl --config FILE, which always applies
them): the site (site.datum, site.row_origin_enu_m, site.row_bearing_deg,
site.row_length_m) and the mission (mission.passes, mission.row_width_m) must be given in
the file; the embedded defaults are the simulation's orchard.

exit codes:
  0    the file is valid (prints OK)
  2    it is not (prints every error: file, key, allowed range)
"""
CTL_EPILOG = """\
examples:
  export MOWER_MQTT_BROKER=mqtt://operator@192.168.1.10:1883
  export MOWER_MQTT_PASSWORD_FILE=~/.config/mower-ctl/operator-password
  mower-ctl ctl --robot mower1 start
  mower-ctl ctl --robot mower1 watch

exit codes:
  0    the command was accepted; status: the state was printed; watch: ended by Ctrl-C
  1    refused (the robot's reason is printed), no answer within --timeout, or the broker
       refused the account or could not be reached
  2    bad usage (no --broker, an unreadable password file)
"""
CONFIG_EPILOG = """\
examples:
  mower-ctl config --dump /etc/mower-ctl/mower.yaml | less
  mower-ctl config --dump config/sim.yaml | mower-ctl check-config -
  mower-ctl config --schema -o mower-ctl.schema.json
      then in the YAML file: # yaml-language-server: $schema=mower-ctl.schema.json

exit codes:
  0    printed
  2    bad usage, or FILE is not a valid configuration (the errors on stderr)
"""
SITE_EPILOG = """\
Stand the antenna over the point (a row end, or the datum), then run it. It opens the GNSS
device of the configuration (gnss.port), waits for RTK fixed (GGA quality 4), averages the
RTK fixed positions and prints the point in WGS84, ready to paste as site.datum or as a
pass's start_wgs84/end_wgs84, and in the row frame of the file's site once that is set.
The point is the antenna's. Stop the service first: one program owns the port.

examples:
  sudo systemctl stop mower-ctl
  sudo -u mower /opt/mower-ctl/venv/bin/mower-ctl site record-row-end --seconds 60

exit codes:
  0    the point was printed
  1    no RTK fixed within --wait, or the device could not open
  2    bad usage or configuration
"""
WEB_EPILOG = """\
The page is static: it talks to the broker's WebSockets listener (web.broker_ws_url, or the
page's own host on port 9001) and logs in there with a broker account; this server never
sees a password. Mosquitto's listener: the shipped drop-in (docs/operator.md, "The
operator's page").

examples:
  mower-ctl web --config /etc/mower-ctl/mower.yaml
  mower-ctl web --config config/sim.yaml --port 8080     then open http://127.0.0.1:8080/

exit codes:
  0    ended by SIGTERM or SIGINT
  2    bad usage or configuration, or the address cannot be bound (not this computer's,
       or taken)
"""
# Flags that only a simulated run reads (argparse dest); refused without --sim.
SIM_ONLY = (
    "scenario",
    "record",
    "map",
    "state_dir",
    "rig",
    "ntrip",
    "lockstep",
    "realtime",
    "speedup",
    "duration",
    "plot",
    "summary_json",
    "fault",
    "reset_at",
    "wait_start",
    "command_at",
)
PLAN_PARAMS_DEFAULT = "paper_sim"
POSITIVE = number_in(0.0, low_open=True)
NON_NEGATIVE = number_in(0.0)


def broker_url(text: str) -> BrokerUrl | str:
    """An argparse ``type``: a broker URL (config/operator.py's rules)."""
    if not text:
        return ""
    try:
        return parse_broker_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def command_at(text: str) -> tuple[float, str]:
    """An argparse ``type``: ``WORD@T``, an operator's command at sim time T >= 0."""
    word, at, t = text.partition("@")
    if not at or word not in COMMAND_WORDS:
        raise argparse.ArgumentTypeError(
            f"must be WORD@T with WORD one of {', '.join(COMMAND_WORDS)} (got {text!r})"
        )
    return NON_NEGATIVE(t), word


def plan_scenario(sc: Scenario, methods: Sequence[str]) -> list[PlanResult]:
    obs = np.array([o.at for o in sc.obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o.radius_m for o in sc.obstacles], dtype=float)
    return [plan(m, sc.planner, sc.row.width_m, sc.start, sc.goal, obs, radii) for m in methods]


def _fmt(v: float | None, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def format_table(sc: Scenario, results: Sequence[PlanResult]) -> str:
    head = (
        f"{'method':<15} {'f':>2} {'S_total(m)':>10} {'omega_max':>10} {'VF':>8} "
        f"{'reason':<19} {'clear(m)':>8} {'steps':>6} | {'paper f':>7} {'S_total':>8} "
        f"{'omega':>7} {'VF':>7}"
    )
    lines = [
        f"{sc.name}  [{sc.source}]  parameters: {sc.planner_set}, step {sc.planner.step_m} m; "
        "omega_max in deg per planning step",
        head,
        "-" * len(head),
    ]
    for r in results:
        pp = sc.paper.get(r.method)
        paper = (
            f"{int(pp.success):>7} {pp.s_total_m:>8.2f} {pp.omega_max:>7.2f} "
            f"{_fmt(pp.vf, '7.4f'):>7}"
            if pp
            else f"{'':>7} {'':>8} {'':>7} {'':>7}"
        )
        lines.append(
            f"{r.method:<15} {int(r.success):>2} {r.s_total_m:>10.2f} "
            f"{r.omega_max_deg_per_step:>10.2f} {r.vf:>8.4f} {r.reason:<19} "
            f"{_fmt(r.min_clearance_m, '8.3f'):>8} {r.steps:>6} | {paper}"
        )
    return "\n".join(lines)


def result_json(scenario_name: str, r: PlanResult) -> dict:
    return {
        "scenario": scenario_name,
        "method": r.method,
        "success": r.success,
        "reason": r.reason,
        "s_total_m": round(r.s_total_m, 6),
        "omega_max_deg_per_step": round(r.omega_max_deg_per_step, 6),
        "vf": round(r.vf, 6),
        "min_clearance_m": None if not math.isfinite(r.min_clearance_m) else r.min_clearance_m,
        "steps": r.steps,
        "path": np.round(r.path, 5).tolist(),
    }


def _plan_usage_error(args: argparse.Namespace) -> str:
    """What is wrong with a combination of plan flags, or ""."""
    if args.random is not None:
        extra = [
            flag
            for flag, given in (
                ("--scenario", args.scenario),
                ("--paper", args.paper),
                ("--plot", args.plot),
                ("--plot-dir", args.plot_dir),
            )
            if given
        ]
        if extra:
            return f"{', '.join(extra)}: not with --random (it draws its own lanes, no figures)"
        return ""
    if args.params != PLAN_PARAMS_DEFAULT:
        return "--params: only with --random (a scenario file names its own parameter set)"
    n = len(PAPER_SCENARIOS) if args.paper else len(args.scenario)
    if n == 0:
        return "give --scenario FILE, --paper or --random N"
    if args.paper and args.scenario:
        return "--paper and --scenario: give one"
    if args.plot and args.plot_dir:
        return "--plot and --plot-dir: give one"
    if args.plot and n > 1:
        return f"--plot PNG is one scenario's figure; for {n} scenarios use --plot-dir DIR"
    return ""


def _cmd_plan(args: argparse.Namespace) -> int:
    methods = METHODS if args.method == "all" else (args.method,)
    problem = _plan_usage_error(args)
    if problem:
        print(f"mower-ctl plan: error: {problem}", file=sys.stderr)
        return EXIT_BAD_USAGE
    if args.random is not None:
        return _cmd_random(args, methods)
    paths = [paper_scenario_path(n) for n in PAPER_SCENARIOS] if args.paper else args.scenario
    try:
        scenarios = [load_scenario(p) for p in paths]
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_USAGE
    out_json: list[dict] = []
    for sc, path in zip(scenarios, paths, strict=True):
        results = plan_scenario(sc, methods)
        if args.json:
            out_json += [result_json(sc.name, r) for r in results]
        else:
            print(format_table(sc, results), end="\n\n")
        png = None
        if args.plot:  # one scenario (_plan_usage_error)
            png = Path(args.plot)
        elif args.plot_dir:
            png = Path(args.plot_dir) / f"{Path(path).stem}.png"
        if png is not None:
            from mower_ctl.plot import plot_plans

            plot_plans(sc, results, png)
            if not args.json:
                print(f"plot: {png}\n")
    if args.json:
        json.dump(out_json, sys.stdout)
        print()
    return 0


def _cmd_random(args: argparse.Namespace, methods: Sequence[str]) -> int:
    from mower_ctl.planning.random_lanes import run_benchmark

    try:
        sets = load_planner_sets()
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_USAGE
    if args.params not in sets:
        print(f"--params: must be one of {', '.join(sorted(sets))}", file=sys.stderr)
        return EXIT_BAD_USAGE
    t0 = time.perf_counter()
    progress = ProgressLine(f"random lanes ({args.random} x {len(methods)} methods)", sys.stderr)
    stats, drawn = run_benchmark(
        args.random, args.seed, tuple(methods), sets[args.params], progress.update
    )
    progress.done()
    rows = [s.as_dict() for s in stats.values()]
    if args.json:
        json.dump(
            {"solvable": args.random, "drawn": drawn, "seed": args.seed, "methods": rows},
            sys.stdout,
        )
        print()
        return 0
    print(
        f"random lanes: {args.random} solvable of {drawn} drawn, seed {args.seed}, "
        f"parameters {args.params}, {time.perf_counter() - t0:.1f} s"
    )
    head = (
        f"| {'method':<15}| success | collision | boundary | local min | max steps "
        f"| mean S_total (m) | mean omega_max (deg/step) |"
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for r in rows:
        c = r["reasons"]
        print(
            f"| {r['method']:<15}| {100 * r['success_rate']:6.1f}% | {c['collision']:>9} "
            f"| {c['boundary_collision']:>8} | {c['local_minimum']:>9} | {c['max_steps']:>9} "
            f"| {r['mean_s_total_m']:>16.2f} | {r['mean_omega_max_deg_per_step']:>25.2f} |"
        )
    return 0


def _cmd_check_config(args: argparse.Namespace) -> int:
    try:
        load_config(args.file, vehicle=args.vehicle)
    except ConfigError as exc:
        print(exc)
        return EXIT_BAD_USAGE
    print("OK")
    return 0


def _cmd_ctl(args: argparse.Namespace) -> int:
    if not args.broker:
        print("mower-ctl ctl: name the broker: --broker URL or $MOWER_MQTT_BROKER", file=sys.stderr)
        return EXIT_BAD_USAGE
    from mower_ctl.ctl_client import run_ctl

    return run_ctl(args)


def _cmd_config(args: argparse.Namespace) -> int:
    if args.schema:
        text = json.dumps(json_schema(Config, "mower-ctl configuration"), indent=2) + "\n"
    else:
        try:
            cfg = load_config(args.dump) if args.dump else Config()
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            return EXIT_BAD_USAGE
        where = args.dump if args.dump not in (None, STDIN) else "standard input"
        title = (
            f"mower-ctl configuration: {where} and the embedded defaults for what it leaves out"
            if args.dump
            else "mower-ctl configuration: the embedded defaults"
        )
        text = dump(cfg, title + "\neach key: its doc; unit; allowed range; default")
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


def _cmd_web(args: argparse.Namespace) -> int:
    import dataclasses

    from mower_ctl.web_server import serve

    try:
        cfg = load_config(args.config)
        change = {k: v for k, v in (("bind_address", args.bind), ("port", args.port)) if v}
        web = dataclasses.replace(cfg.web, **change)
        return serve(web, cfg.operator)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_USAGE
    except ValueError as exc:
        print(f"mower-ctl web: {exc}", file=sys.stderr)
        return EXIT_BAD_USAGE
    except OSError as exc:
        where = f"{args.bind or cfg.web.bind_address}:{args.port or cfg.web.port}"
        print(f"mower-ctl web: cannot listen on {where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_USAGE


def _cmd_site(args: argparse.Namespace) -> int:
    from drivers.serial_port import DeviceNotFoundError
    from mower_ctl.site_survey import (
        SurveyError,
        format_report,
        record_point,
        report,
        survey_inputs,
    )

    try:
        inputs = survey_inputs(args.config)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_USAGE
    try:
        point = record_point(
            inputs.port, args.seconds, args.wait, say=lambda m: print(m, file=sys.stderr)
        )
    except (SurveyError, DeviceNotFoundError, OSError) as exc:
        print(f"mower-ctl site record-row-end: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    r = report(point, inputs)
    print(json.dumps(r) if args.json else format_report(r, inputs.why_no_site))
    return 0


class VersionAction(argparse.Action):
    """``--version``: asks git only when given (mower_ctl/version.py)."""

    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        from mower_ctl.version import version_text

        print(version_text())
        parser.exit()


def _parser(prog: str, description: str, epilog: str, **kw) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog=prog,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kw,
    )


def build_parser() -> argparse.ArgumentParser:
    ap = _parser(
        "mower-ctl",
        "mower-ctl subcommands (the controller itself: mower-ctl --help).",
        RUN_EPILOG,
    )
    sub = ap.add_subparsers(dest="command", required=True)
    p = add_command(
        sub,
        "plan",
        help="plan paper or random scenarios and evaluate them",
        description="Plan scenarios offline with the planner methods and evaluate them\n"
        "(eq. 9-13 of the paper): a table with the paper's numbers beside ours, or JSON.",
        epilog=PLAN_EPILOG,
    )
    p.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="FILE",
        help="a scenario file (repeatable), e.g. config/scenarios/paper_sim_1.yaml",
    )
    p.add_argument("--paper", action="store_true", help="all six paper scenarios")
    p.add_argument(
        "--method", default="all", choices=("all", *METHODS), help="planner method (default: all)"
    )
    p.add_argument("--json", action="store_true", help="JSON on stdout instead of the table")
    p.add_argument("--plot", metavar="PNG", help="figure of the one scenario given")
    p.add_argument("--plot-dir", metavar="DIR", help="one figure per scenario, DIR/<scenario>.png")
    p.add_argument(
        "--random",
        type=number_in(1, kind=int),
        default=None,
        metavar="N",
        help="the randomized benchmark on N solvable lanes (N >= 1)",
    )
    p.add_argument("--seed", type=int, default=1, help="seed of --random (default: 1)")
    p.add_argument(
        "--params",
        default=PLAN_PARAMS_DEFAULT,
        help=f"planner parameter set of --random (config/planner.yaml; default "
        f"{PLAN_PARAMS_DEFAULT})",
    )
    p.set_defaults(func=_cmd_plan)
    c = add_command(
        sub,
        "check-config",
        help="validate a configuration file",
        description="Validate a controller configuration file without opening any device.",
        epilog=CHECK_EPILOG,
    )
    c.add_argument("file", help="the YAML file, e.g. /etc/mower-ctl/mower.yaml; - reads stdin")
    c.add_argument(
        "--vehicle",
        action="store_true",
        help="a vehicle's file: site and mission must be given (as the vehicle entry checks)",
    )
    c.set_defaults(func=_cmd_check_config)
    k = add_command(
        sub,
        "config",
        help="print the effective configuration, or its JSON Schema",
        description="Print every key of the effective configuration (a file's values, the\n"
        "embedded defaults for what it leaves out) with its value, unit, range, default and\n"
        "doc, as YAML that check-config accepts; or write a JSON Schema of the configuration\n"
        "files for an editor to validate YAML against.",
        epilog=CONFIG_EPILOG,
    )
    what = k.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--dump",
        nargs="?",
        const="",
        metavar="FILE",
        help="the effective configuration of FILE (- reads stdin); without FILE the defaults",
    )
    what.add_argument("--schema", action="store_true", help="the JSON Schema")
    k.add_argument("-o", "--output", metavar="FILE", help="write there instead of stdout")
    k.set_defaults(func=_cmd_config)

    o = add_command(
        sub,
        "ctl",
        help="command a robot or watch it over the broker",
        description="A client of the robot's operator interface (MQTT topics mower/ID/...):\n"
        "send a command and print its result, print the state once, or watch events.",
        epilog=CTL_EPILOG,
    )
    o.add_argument(
        "action",
        choices=(*COMMAND_WORDS, "status", "watch"),
        help="a command for the robot, or status (its state once) or watch (events, state)",
    )
    o.add_argument(
        "--broker",
        type=broker_url,
        default=os.environ.get("MOWER_MQTT_BROKER", ""),
        metavar="URL",
        help="mqtt://USER@HOST:PORT or mqtts://... (default: $MOWER_MQTT_BROKER)",
    )
    o.add_argument(
        "--robot",
        default=os.environ.get("MOWER_ROBOT_ID", "mower1"),
        metavar="ID",
        help="the robot's id (default: $MOWER_ROBOT_ID, else mower1)",
    )
    o.add_argument(
        "--password-file",
        metavar="FILE",
        help="the account's password (default: $MOWER_MQTT_PASSWORD_FILE)",
    )
    o.add_argument("--ca-file", metavar="FILE", help="mqtts: the CA that signed the broker")
    o.add_argument(
        "--timeout",
        type=POSITIVE,
        default=5.0,
        metavar="S",
        help="wait this long for the answer or the state (default 5 s)",
    )
    o.set_defaults(func=_cmd_ctl)

    s = add_command(
        sub,
        "site",
        help="commissioning: record a point of the site from the RTK fix",
        description="Commissioning tools for the site (docs/deploy.md, step 5).",
        epilog=SITE_EPILOG,
    )
    what_site = s.add_subparsers(dest="site_command", required=True)
    r = add_command(
        what_site,
        "record-row-end",
        help="average the RTK fix and print the point (WGS84 and row frame)",
        description="Record a point of the site (a row end, the datum) from the receiver's "
        "averaged RTK fixed position.",
        epilog=SITE_EPILOG,
    )
    r.add_argument(
        "--config",
        metavar="FILE",
        default="/etc/mower-ctl/mower.yaml",
        help="its gnss section and its site (default: /etc/mower-ctl/mower.yaml)",
    )
    r.add_argument(
        "--seconds",
        type=POSITIVE,
        default=30.0,
        metavar="N",
        help="average the RTK fixed positions over N s once fixed (default 30)",
    )
    r.add_argument(
        "--wait",
        type=POSITIVE,
        default=300.0,
        metavar="S",
        help="give up when RTK fixed has not come within S s (default 300)",
    )
    r.add_argument("--json", action="store_true", help="JSON on stdout instead of the text")
    r.set_defaults(func=_cmd_site)
    w = add_command(
        sub,
        "web",
        help="serve the operator's page (a browser client of the broker)",
        description="Serve the operator's page: a live map and the robot's controls for a\n"
        "phone or a laptop, talking MQTT over the broker's WebSockets listener.",
        epilog=WEB_EPILOG,
    )
    w.add_argument(
        "--config",
        metavar="FILE",
        default="/etc/mower-ctl/mower.yaml",
        help="its web and operator sections (default: /etc/mower-ctl/mower.yaml)",
    )
    w.add_argument(
        "--bind", metavar="IP", help="listen on this address (default: web.bind_address)"
    )
    w.add_argument(
        "--port",
        type=number_in(1, 65535, kind=int),
        metavar="N",
        help="and this port (default: web.port)",
    )
    w.set_defaults(func=_cmd_web)
    from mower_ctl.recording.commands import add_parsers as add_recording_parsers

    add_recording_parsers(sub)
    from mower_ctl.mission_cli import add_parser as add_mission_parser

    add_mission_parser(sub)
    from mower_ctl.campaign.command import add_parser as add_campaign_parser

    add_campaign_parser(sub)
    return ap


def build_run_parser() -> argparse.ArgumentParser:
    ap = _parser(
        "mower-ctl",
        "Run the controller: on the vehicle's devices, or with --sim against the simulated\n"
        "orchard. Subcommands (each with --help): plan, check-config, config, ctl, site,\n"
        "web, mission, record, replay, campaign.",
        RUN_EPILOG,
    )
    ap.add_argument(
        "--config",
        metavar="FILE",
        help="default: /etc/mower-ctl/mower.yaml (vehicle) or config/sim.yaml (--sim)",
    )
    ap.add_argument("--sim", action="store_true", help="drive a simulated orchard")
    ap.add_argument(
        "--version",
        action=VersionAction,
        help="print the version and the git commit it was built from, and exit",
    )
    op = ap.add_argument_group("operator link (both; override the configuration's operator)")
    op.add_argument(
        "--broker",
        metavar="URL",
        help="mqtt://USER@HOST:PORT or mqtts://...: report to and take commands from it (the "
        "password from operator.password_file or $MOWER_MQTT_PASSWORD_FILE, never here)",
    )
    op.add_argument("--robot-id", metavar="ID", help="topics mower/ID/...")
    sim = ap.add_argument_group("simulation (only with --sim)")
    sim.add_argument("--scenario", metavar="FILE", help="the orchard lane (default: paper_field_1)")
    sim.add_argument(
        "--map",
        metavar="FILE",
        help="a whole block from its GeoJSON map (docs/missions.md); --scenario then adds "
        "its obstacles, in the frame of the block's first lane",
    )
    sim.add_argument(
        "--state-dir",
        metavar="DIR",
        help="with --map: keep the block's progress there and resume an interrupted block "
        "from it (default: the run's own temporary folder, no resume)",
    )
    sim.add_argument(
        "--rig",
        metavar="FILE",
        help="the simulated robot, its truth apart from the configuration's belief "
        "(sim_hw/rig.py; default: config/sim-rig.yaml, the nominal robot)",
    )
    sim.add_argument(
        "--ntrip",
        metavar="URL",
        help="ntrip://USER@HOST:PORT/MOUNT: RTK corrections from this caster (the password "
        "from ntrip.password_file or $MOWER_NTRIP_PASSWORD_FILE) instead of the simulated one",
    )
    mode = sim.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep", action="store_true", help="stepped simulated time (the default)"
    )
    mode.add_argument(
        "--realtime",
        action="store_true",
        help="paced on the wall clock; SIGTERM/SIGINT end in a controlled stop",
    )
    sim.add_argument(
        "--speedup",
        type=POSITIVE,
        default=None,
        metavar="X",
        help="lockstep paced at X times real time, X > 0 (default: as fast as it goes)",
    )
    sim.add_argument(
        "--duration",
        type=POSITIVE,
        default=None,
        metavar="S",
        help="seconds of simulated time, S > 0 (default: 60 s + 4x the lane at cruise speed)",
    )
    sim.add_argument("--plot", metavar="PNG", help="figure of the run (true and fused paths)")
    sim.add_argument("--summary-json", metavar="FILE", help="the run's summary as JSON")
    sim.add_argument(
        "--record",
        metavar="FILE",
        help="record the run's raw inputs and decisions as MCAP (docs/recording.md)",
    )
    sim.add_argument(
        "--fault",
        action="append",
        metavar="KIND@T[+D]",
        help="inject a fault at T s for D s (repeatable; the kinds: below)",
    )
    sim.add_argument(
        "--reset-at",
        action="append",
        type=NON_NEGATIVE,
        metavar="T",
        help="the operator resets a latched fault at sim time T >= 0 (repeatable; on the "
        "vehicle: SIGUSR1)",
    )
    sim.add_argument(
        "--wait-start",
        action="store_true",
        help="as the vehicle: IDLE until a start command, a completed mission back to IDLE",
    )
    sim.add_argument(
        "--command-at",
        action="append",
        type=command_at,
        metavar="WORD@T",
        help="an operator's command at sim time T (repeatable): start, pause, resume, stop, "
        "abort, reset, mark; with --wait-start the run ends once all were given and it stands IDLE",
    )
    return ap


SUBCOMMANDS = (
    "plan", "check-config", "config", "ctl", "site", "web", "mission", "record", "replay",
    "campaign",
)  # fmt: skip


def sim_only_flags_given(ap: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The simulation-only flags on the command line (their option strings)."""
    return [
        "--" + dest.replace("_", "-")
        for dest in SIM_ONLY
        if getattr(args, dest) != ap.get_default(dest)
    ]


def _main(argv: list[str]) -> int:
    if argv and argv[0] in SUBCOMMANDS:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    ap = build_run_parser()
    args = ap.parse_args(argv)
    if not args.sim and (given := sim_only_flags_given(ap, args)):
        ap.error(f"{', '.join(given)}: simulation only, add --sim (on the vehicle: --config only)")
    if args.realtime and args.speedup is not None:
        ap.error("--speedup paces a lockstep run; --realtime runs at 1x: give one")
    keep_freed_memory()  # no page faults in the loop's steady state (rtproc.py)
    if args.sim and args.map:
        from mower_ctl.mission_sim import run_block_cli

        return run_block_cli(args)
    if args.sim:
        from mower_ctl.sim import run_cli

        return run_cli(args)
    from mower_ctl.vehicle import run_vehicle

    return run_vehicle(args)


def main(argv: list[str] | None = None) -> int:
    """The console script; returns the exit code (mower_base.cmdline)."""
    configure_logging()  # under systemd: each line with its journal priority (journal.py)
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    return run_command(lambda: _main(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    sys.exit(main())

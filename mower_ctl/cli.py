"""mower-ctl command line.

mower-ctl plan --scenario FILE [--method NAME|all] [--json] [--plot PNG]
mower-ctl plan --paper [--plot-dir DIR]            all six paper scenarios
mower-ctl plan --random N --seed S [--params NAME] the randomized benchmark
mower-ctl check-config FILE                        OK, or every error (exit 0 or 2)
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mower_ctl.config import ConfigError, Scenario, load_config, load_planner_sets, load_scenario
from mower_ctl.config.scenario import PAPER_SCENARIOS, paper_scenario_path
from mower_ctl.messages import PlanResult
from mower_ctl.planning.apf import METHODS, plan
from mower_ctl.rtproc import keep_freed_memory

log = logging.getLogger(__name__)
EXIT_BAD_INPUT = 2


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


def _cmd_plan(args: argparse.Namespace) -> int:
    methods = METHODS if args.method == "all" else (args.method,)
    if args.random:
        return _cmd_random(args, methods)
    paths = [paper_scenario_path(n) for n in PAPER_SCENARIOS] if args.paper else args.scenario
    if not paths:
        print("plan: give --scenario FILE, --paper or --random N", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenarios = [load_scenario(p) for p in paths]
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    out_json: list[dict] = []
    for sc, path in zip(scenarios, paths, strict=True):
        results = plan_scenario(sc, methods)
        if args.json:
            out_json += [result_json(sc.name, r) for r in results]
        else:
            print(format_table(sc, results), end="\n\n")
        png = None
        if args.plot and len(scenarios) == 1:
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
        return EXIT_BAD_INPUT
    if args.params not in sets:
        print(f"--params: must be one of {', '.join(sorted(sets))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    t0 = time.perf_counter()
    stats, drawn = run_benchmark(args.random, args.seed, tuple(methods), sets[args.params])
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
        load_config(args.file)
    except ConfigError as exc:
        print(exc)
        return EXIT_BAD_INPUT
    print("OK")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mower-ctl", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan paper or random scenarios and evaluate them")
    p.add_argument("--scenario", action="append", default=[], metavar="FILE")
    p.add_argument("--paper", action="store_true", help="all six paper scenarios")
    p.add_argument("--method", default="all", choices=("all", *METHODS))
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--plot-dir", metavar="DIR")
    p.add_argument("--random", type=int, default=0, metavar="N")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--params", default="paper_sim", help="parameter set for --random")
    p.set_defaults(func=_cmd_plan)
    c = sub.add_parser("check-config", help="validate a configuration file")
    c.add_argument("file")
    c.set_defaults(func=_cmd_check_config)
    return ap


def build_run_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mower-ctl", description="Run the controller (subcommands: plan, check-config)."
    )
    ap.add_argument(
        "--config",
        metavar="FILE",
        help="default: /etc/mower-ctl/mower.yaml (vehicle) or config/sim.yaml (--sim)",
    )
    ap.add_argument("--sim", action="store_true", help="drive a simulated orchard")
    ap.add_argument("--scenario", metavar="FILE", help="default: paper_field_1")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="stepped simulation (default)")
    mode.add_argument("--realtime", action="store_true", help="paced on the wall clock")
    ap.add_argument(
        "--speedup",
        type=float,
        default=None,
        metavar="X",
        help="lockstep paced at X times real time (default: as fast as it goes)",
    )
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="sim seconds")
    ap.add_argument("--plot", metavar="PNG")
    ap.add_argument("--summary-json", metavar="FILE")
    ap.add_argument("--fault", action="append", metavar="KIND@T", help="repeatable")
    ap.add_argument(
        "--reset-at",
        action="append",
        type=float,
        metavar="T",
        help="--sim: the operator resets a latched fault at sim time T (vehicle: SIGUSR1)",
    )
    return ap


SUBCOMMANDS = ("plan", "check-config")


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SUBCOMMANDS:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    args = build_run_parser().parse_args(argv)
    keep_freed_memory()  # no page faults in the loop's steady state (rtproc.py)
    if args.sim:
        from mower_ctl.sim import run_cli

        return run_cli(args)
    from mower_ctl.vehicle import run_vehicle

    return run_vehicle(args)


if __name__ == "__main__":
    sys.exit(main())

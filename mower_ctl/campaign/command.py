"""``mower-ctl campaign``: N generated orchards through the lockstep simulation, one report."""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

from mower_base.cmdline import EXIT_BAD_USAGE, ProgressLine, add_command, number_in
from mower_base.params import ConfigError

# Without --config: the simulation's configuration with a 1.2 m blade, so that a lane of
# 2.6-3.6 m is 2-3 passes and a campaign of 200 small blocks fits an hour on two cores
# (docs/campaigns.md); --config FILE runs the file as it is.
CAMPAIGN_OVERLAY = "\n# mower-ctl campaign's default\nmission:\n  cut_width_m: 1.2\n"
CAMPAIGN_OVERLAY_TEXT = "mission.cut_width_m 1.2"

EPILOG = """\
examples:
  mower-ctl campaign --orchards 200 --seed 1
  mower-ctl campaign --orchards 50 --seed 7 --fault-mix none=1,person=1 --json > report.json
  mower-ctl campaign --orchards 1000 --seed 1 --scheduler tcp://10.0.0.5:8786 --out out/c1
  mower-ctl campaign --seed 1 --index 17         one orchard again (a worst case's command)

Each orchard is drawn from the seed and its index alone (docs/campaigns.md): the same seed
gives the same orchards and the same results with any --workers and on any cluster.
--fault-mix KIND=WEIGHT,...: each orchard draws at most one fault, KIND one of none,
lidar-silence, lidar-blind, lidar-flood, gnss-loss, rtk-float, gnss-jump, gnss-implausible,
imu-silence, drive-heartbeat, drive-fault, person (the --sim --fault kinds), with chances
in proportion to the weights.

exit codes:
  0  the campaign ran (the report says which orchards failed and why)
  2  bad usage or configuration, or the scheduler could not be reached
"""


def add_parser(sub) -> None:
    from mower_ctl.campaign.orchards import DEFAULT_FAULT_MIX

    c = add_command(
        sub,
        "campaign",
        help="closed-loop runs over many generated orchards, one report",
        description="Generate orchard blocks from a seed, drive each through the full lockstep "
        "simulation and report success, collisions, row crossings, fence violations, "
        "coverage, stops by reason and the worst cases (docs/campaigns.md).",
        epilog=EPILOG,
    )
    which = c.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--orchards", type=number_in(1, kind=int), metavar="N", help="orchards 0 .. N-1"
    )
    which.add_argument(
        "--index",
        type=number_in(0, kind=int),
        action="append",
        metavar="I",
        help="only orchard I (repeatable): a worst case again",
    )
    c.add_argument("--seed", type=number_in(0, kind=int), required=True, metavar="S", help="S >= 0")
    c.add_argument(
        "--workers",
        type=number_in(1, kind=int),
        default=None,
        metavar="K",
        help="local processes (default: every core, os.cpu_count())",
    )
    c.add_argument(
        "--fault-mix",
        default=DEFAULT_FAULT_MIX,
        metavar="MIX",
        help=f"KIND=WEIGHT,... (default {DEFAULT_FAULT_MIX})",
    )
    c.add_argument(
        "--config",
        metavar="FILE",
        help=f"the controller's configuration (default: config/sim.yaml with "
        f"{CAMPAIGN_OVERLAY_TEXT})",
    )
    c.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://HOST:PORT): run there instead of the local pool",
    )
    c.add_argument(
        "--sim-cap-s",
        type=number_in(0, low_open=True),
        default=None,
        metavar="S",
        help="end every run after S s of simulated time (default: 1.5 x its planned time "
        "+ 30 s + its fault's)",
    )
    c.add_argument("--json", action="store_true", help="the report as one JSON object on stdout")
    c.add_argument(
        "--out",
        metavar="DIR",
        help="write report.json and, per orchard, its map (orchards/NNNNN.geojson) and its "
        "run's summary (orchards/NNNNN.json); with --scheduler DIR is on the workers' disks",
    )
    c.set_defaults(func=cmd_campaign)


def cmd_campaign(args: argparse.Namespace) -> int:
    from mower_ctl.campaign.engine import ClusterError, run_cluster, run_local
    from mower_ctl.campaign.orchards import fault_mix_text, parse_fault_mix
    from mower_ctl.campaign.report import aggregate, format_text
    from mower_ctl.campaign.run import CampaignSettings, reproduce_command, run_orchard
    from mower_ctl.sim import DEFAULT_CONFIG

    if args.scheduler and args.workers is not None:
        print("mower-ctl campaign: --workers is the local pool's; not with --scheduler",
              file=sys.stderr)  # fmt: skip
        return EXIT_BAD_USAGE
    try:
        mix = parse_fault_mix(args.fault_mix)
        if args.config:
            text = Path(args.config).read_text(encoding="utf-8")
        else:
            text = Path(DEFAULT_CONFIG).read_text(encoding="utf-8") + CAMPAIGN_OVERLAY
        settings = CampaignSettings(
            args.seed,
            mix,
            text,
            config_arg=args.config,
            out_dir=str(Path(args.out).resolve()) if args.out else None,
            sim_cap_s=args.sim_cap_s,
        )
        settings.config()  # a bad file is exit 2 here, not a failure in every run
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
    except (ConfigError, ValueError) as exc:
        print(f"mower-ctl campaign: {exc}", file=sys.stderr)
        return EXIT_BAD_USAGE
    except OSError as exc:
        print(f"mower-ctl campaign: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_USAGE
    indices = sorted(set(args.index)) if args.index else list(range(args.orchards))
    fn = functools.partial(run_orchard, settings)
    progress = ProgressLine(f"campaign (seed {args.seed})", sys.stderr, period_s=5.0)
    t0 = time.monotonic()
    try:
        if args.scheduler:
            engine = f"Dask scheduler {args.scheduler}"
            results = run_cluster(fn, indices, args.scheduler, progress.update)
        else:
            workers = min(args.workers or os.cpu_count() or 1, len(indices))
            engine = f"local pool of {workers} processes"
            results = run_local(fn, indices, workers, progress.update)
    except ClusterError as exc:
        print(f"mower-ctl campaign: {exc}", file=sys.stderr)
        return EXIT_BAD_USAGE
    wall = time.monotonic() - t0
    progress.done()
    for r in results:  # a run that produced no result of its own still gets its command
        r.setdefault("command", reproduce_command(settings, r["index"]))
    campaign = {
        "seed": args.seed,
        "indices": indices if args.index else None,
        "fault_mix": fault_mix_text(mix),
        "config": args.config or f"config/sim.yaml with {CAMPAIGN_OVERLAY_TEXT}",
    }
    rep = aggregate(campaign, results)
    rep["timing"] = {
        "wall_s": round(wall, 2),
        "engine": engine,
        "sim_per_wall": round(rep["sim_time_s"] / wall, 3) if wall > 0 else None,
    }
    if args.out:
        path = Path(args.out) / "report.json"
        path.write_text(json.dumps(rep, indent=2) + "\n", encoding="utf-8")
    if args.json:
        json.dump(rep, sys.stdout)
        print()
    else:
        print(format_text(rep))
    return 0

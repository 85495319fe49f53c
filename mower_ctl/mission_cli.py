"""``mower-ctl mission plan``: a block's plan from its map, beside plain boustrophedon.

The text (or ``--json``) lists the lanes in driving order with their passes, the turns with
their types and lengths, the working and non-working distances of the plan and of
boustrophedon on the same passes; ``--plot`` draws the block, the passes and the turns.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter

from mower_base.cmdline import EXIT_BAD_USAGE, add_command
from mower_base.params import ConfigError
from mower_ctl.config import Config, load_config

EPILOG = """\
examples:
  mower-ctl mission plan --map config/maps/example_block.geojson
  mower-ctl mission plan --map block.geojson --config /etc/mower-ctl/mower.yaml --json
  mower-ctl mission plan --map block.geojson --plot out/block.png

The map format, the plan and how to draw a map: docs/missions.md.

exit codes:
  0  planned
  2  a bad map or configuration (the message names the feature or the key)
"""


def add_parser(sub) -> None:
    m = add_command(
        sub,
        "mission",
        help="plan a whole block from its GeoJSON map",
        description="Missions over a whole orchard block (docs/missions.md).",
        epilog=EPILOG,
    )
    what = m.add_subparsers(dest="mission_command", required=True)
    p = add_command(
        what,
        "plan",
        help="the order of lanes and passes, the headland turns, beside boustrophedon",
        description="Plan a block: passes per lane, their order, the headland turns; the "
        "same passes in plain boustrophedon order beside it.",
        epilog=EPILOG,
    )
    p.add_argument("--map", required=True, metavar="FILE", help="the block's GeoJSON map")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="the controller's configuration (its mission and drives sections; default: "
        "the embedded defaults)",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--plot", metavar="PNG", help="a figure of the block and the plan")
    p.set_defaults(func=cmd_mission)


def cmd_mission(args: argparse.Namespace) -> int:
    from mower_ctl.mission.geomap import load_map
    from mower_ctl.mission.plan import plan_mission, plan_summary

    try:
        cfg = load_config(args.config) if args.config else Config()
        m = load_map(args.map)
        plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_USAGE
    summary = plan_summary(plan)
    if args.plot:
        from mower_ctl.mission_plot import plot_plan

        summary["plot"] = str(plot_plan(plan, args.plot))
    print(json.dumps(summary, indent=1) if args.json else format_summary(summary))
    return 0


def format_summary(s: dict) -> str:
    lines = [
        f"map {s['map']} (datum from {s['datum']['from']}), turning radius "
        f"{s['turn_radius_m']:.2f} m"
    ]
    lines.append("lanes in driving order:")
    for lane in s["lanes"]:
        lines.append(
            f"  {lane['id']:>12}  {lane['passes']} passes  {lane['length_m']:7.2f} m "
            f"long  {lane['width_m']:5.2f} m wide  bearing {lane['bearing_deg']:.1f} deg"
        )
    order = ", ".join(f"{p['lane']}#{p['index']}" for p in s["passes"])
    lines.append(f"passes: {order}")
    kinds = Counter(t["type"] for t in s["turns"])
    lengths = ", ".join(f"{t['type']} {t['length_m']:.1f}" for t in s["turns"])
    lines.append(f"turns ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}): {lengths}")
    lines.append(
        f"working {s['working_m']:.1f} m, non-working {s['non_working_m']:.1f} m; "
        f"boustrophedon non-working {s['boustrophedon_non_working_m']:.1f} m "
        f"({100 * s['non_working_saving_fraction']:.0f} % saved); no order of these turns "
        f"under {s['non_working_bound_m']:.1f} m"
    )
    lines.append(f"headland depth used {s['headland_depth_m']:.2f} m")
    if "plot" in s:
        lines.append(f"figure: {s['plot']}")
    return "\n".join(lines)

"""A 12-lane block, planned and driven unattended in lockstep (printed; exit 1 if a check fails).

The block: 12 lanes of unequal width (3.2 to 3.8 m) and length, every other row 2 degrees off
parallel, a missing tree, one keep-out in the headland, three obstacles at random places in
random lanes (``--seed``). Printed:

1. The plan against its anchor, plain boustrophedon on the same passes and map: the
   non-working distances and their ratio (the issue asks at least 30 % less), the turn types,
   the headland depth the turns use, and the planning time.
2. With ``--drive`` (the default; ``--plan-only`` skips it): the block driven by
   ``mower-ctl --sim --map`` in lockstep: passes driven, repeated, skipped, collisions, fence
   violations, coverage, the largest gap, the turn time median, sim and wall time.

Usage: python bench/bench_mission.py [--seed N] [--plan-only] [--plot PNG]
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections import Counter

import numpy as np

from mower_base.scenario import ObstacleSpec
from mower_ctl.config import load_config
from mower_ctl.mission.blockgen import BlockSpec, block_geojson
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import plan_mission
from mower_ctl.mission_sim import BlockRun, write_outputs
from mower_ctl.sim import DEFAULT_CONFIG, public

LANES = 12


def block_spec(rng: random.Random) -> BlockSpec:
    rows = LANES + 1
    return BlockSpec(
        lanes=LANES,
        lane_width_m=[round(rng.uniform(3.2, 3.8), 2) for _ in range(LANES)],
        row_length_m=[round(rng.uniform(13.0, 16.0), 1) for _ in range(rows)],
        row_start_m=[round(rng.uniform(-0.5, 0.5), 2) for _ in range(rows)],
        row_angle_deg=[2.0 if k % 2 else 0.0 for k in range(rows)],
        bearing_deg=75.0,
        missing={5: [3]},
        headland_m=5.0,
        keepouts_sd=(((-4.6, 8.0), (-3.6, 8.0), (-3.6, 9.5), (-4.6, 9.5)),),
    )


def random_obstacles(plan, rng: random.Random, n: int = 3) -> list[ObstacleSpec]:
    """In random lanes at random places of their mowable band, in the first lane's frame."""
    out = []
    lane0 = plan.lanes[0].frame
    for lane in rng.sample(list(plan.lanes), n):
        s = rng.uniform(3.0, lane.length_m - 3.0)
        lo = lane.d_at("right", s) + 0.8
        hi = lane.d_at("left", s) - 0.8
        x, y = lane.frame.to_enu(s, rng.uniform(lo, hi))
        out.append(ObstacleSpec(at=lane0.to_row(x, y), radius_m=0.1, height_m=0.6))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--plan-only", action="store_true")
    ap.add_argument("--plot", metavar="PNG")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    cfg = load_config(DEFAULT_CONFIG)
    m = map_from_geojson(block_geojson(block_spec(rng)), f"bench block (seed {args.seed})")
    t0 = time.perf_counter()
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    plan_s = time.perf_counter() - t0
    nw, bn = plan.plan.non_working_m, plan.boustrophedon.non_working_m
    kinds = Counter(t.type for t in plan.turns)
    bkinds = Counter(t.type for t in plan.boustrophedon.turns)
    depth = max(t.headland_depth_m for t in plan.turns)
    print(
        f"block: {len(plan.lanes)} lanes, {len(plan.passes)} passes, working "
        f"{plan.plan.working_m:.1f} m; planned in {plan_s:.2f} s"
    )
    print(
        f"non-working: plan {nw:.1f} m, boustrophedon {bn:.1f} m (anchor); ratio "
        f"{nw / bn:.3f} ({100 * (1 - nw / bn):.1f} % less); boustrophedon turns that do not "
        f"fit the map: {plan.boustrophedon.unfit_turns}"
    )
    print(
        f"no order of these turns is shorter than {plan.order_bound_m:.1f} m (assignment "
        f"bound, {100 * (1 - plan.order_bound_m / bn):.1f} % below boustrophedon)"
    )
    print(
        f"turns: plan {dict(kinds)}, boustrophedon {dict(bkinds)}; headland depth used "
        f"{depth:.2f} m"
    )
    checks = {"non-working >= 30 % below boustrophedon": nw <= 0.7 * bn}
    if not args.plan_only:
        obstacles = random_obstacles(plan, rng)
        run = BlockRun(plan, cfg, obstacles)
        t0 = time.monotonic()
        summary = run.run()
        s = public(summary)
        print(
            f"driven: {s['passes_driven']}/{s['passes_planned']} passes, repeated "
            f"{s['passes_repeated']}, skipped {s['passes_skipped']}, collisions "
            f"{len(s['collisions'])}, fence violations {s['fence_violations']}, coverage "
            f"{100 * s['coverage_fraction']:.2f} %, largest gap {s['largest_gap_m']:.2f} m, "
            f"gaps listed {len(s['gaps'])}, turn time median {s['turn_time_median_s']} s, "
            f"misaligned hand-overs {s['handovers_misaligned']}, touch-ups {s['touch_ups']} "
            f"({s['touch_up_m']:.1f} m, {s['touch_ups_unfit']} left for want of room); sim "
            f"{s['sim_time_s']:.0f} s "
            f"in {time.monotonic() - t0:.0f} s wall ({s['reason']})"
        )
        obs = np.array(s["obstacles_enu_m"], dtype=float).reshape(-1, 2)
        for g in s["gaps"]:  # where each listed gap lies: beside an obstacle, or not
            near = float(np.hypot(*(obs - (g["x_m"], g["y_m"])).T).min()) if len(obs) else None
            print(
                f"  gap at ({g['x_m']:.1f}, {g['y_m']:.1f}) m: {g['width_m']:.2f} m wide, "
                f"{g['area_m2']:.3f} m2, nearest obstacle "
                + ("none" if near is None else f"{near:.2f} m")
            )
        print(
            f"  hand-overs: worst {s['handover_lateral_max_m']} m, "
            f"{s['handover_heading_max_deg']} deg; farthest off a turn's path "
            f"{s['turn_tracking_max_m']} m"
        )
        checks |= {
            "completed": s["success"],
            "0 skipped or repeated": s["passes_skipped"] == 0 and s["passes_repeated"] == 0,
            "0 collisions": not s["collisions"],
            "0 fence violations": s["fence_violations"] == 0,
            "coverage >= 98 %": s["coverage_fraction"] >= 0.98,
        }
        if args.plot:
            print("figure, coverage:", *write_outputs(plan, summary, args.plot))
    for name, ok in checks.items():
        print(f"{'PASS' if ok else 'FAIL'}  {name}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

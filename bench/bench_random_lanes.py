"""improved-plus on many random lanes (mower_ctl/planning/random_lanes.py), seed by seed.

    python bench/bench_random_lanes.py [--n 500] [--seeds 1,2,3] [--methods improved-plus]

Each seed's first ``--n`` solvable layouts (paper sim parameters, a 4 m lane, obstacles of
0.1 m radius), each method planned on every one. Printed per seed and method: the success
rate, the failures by reason, the smallest clearance of a successful plan, and the time per
layout (its solvability search and every method's plan) as a ratio to the first seed's
(the anchor, measured in this run). Printed, never asserted: tests/unit/test_random_lanes.py
holds the 99 % floor on the first 100 layouts of seed 1; this is the long run (500 layouts
of one seed: about 45 s here). ``mower-ctl plan --random N --seed S`` prints the README's
table of all methods.
"""

from __future__ import annotations

import argparse
import time

from mower_ctl.config.planner import PAPER_SIM
from mower_ctl.planning.random_lanes import run_benchmark


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="solvable layouts per seed")
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated seeds")
    ap.add_argument("--methods", default="improved-plus", help="comma-separated methods")
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    anchor_s = None
    for seed in (int(s) for s in args.seeds.split(",")):
        t0 = time.perf_counter()
        stats, drawn = run_benchmark(args.n, seed, methods, PAPER_SIM)
        per_layout_s = (time.perf_counter() - t0) / args.n
        anchor_s = anchor_s or per_layout_s
        for m in methods:
            d = stats[m].as_dict()
            fails = {k: v for k, v in d["reasons"].items() if k != "success" and v}
            clearance = d["min_clearance_m"]
            print(
                f"seed {seed} {m}: success {d['success_rate']:.1%} of {d['runs']}"
                f" ({drawn} drawn), failures {fails or 'none'},"
                f" min clearance {clearance if clearance is None else round(clearance, 3)} m,"
                f" time per layout x{per_layout_s / anchor_s:.2f} of the first seed's"
            )


if __name__ == "__main__":
    main()

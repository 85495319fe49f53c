"""Planner benchmark: a whole 20 m plan per method, and one controller tick.

A tick is what the controller does every loop period: roll the heading function out 5 m
ahead of the current pose (paper_field parameters, 0.1 m steps = 50 steps) among 6, 60 or
600 obstacles. For improved-plus the navigation grid is built once per obstacle update
(per LiDAR scan, 10 Hz), not per tick; its build time is printed apart.

Printed, never asserted. Ratios are against an anchor measured in the same run: the
traditional method's plan of paper sim 1, and the 6-obstacle tick.

    python bench/bench_planner.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from mower_base.scenario import paper_scenario_path
from mower_ctl.cli import plan_scenario
from mower_ctl.config import load_scenario
from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.planning.apf import METHODS, FieldPlanner

LOOKAHEAD_M = 5.0


def median_s(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_plans(repeat: int) -> None:
    sc = load_scenario(paper_scenario_path("paper_sim_1"))
    anchor = median_s(lambda: plan_scenario(sc, ["traditional"]), repeat)
    print(f"whole 20 m plan, paper sim 1 (median of {repeat}); anchor = traditional")
    print(f"  {'method':<15} {'ms':>8} {'x anchor':>9}")
    for m in METHODS:
        t = median_s(lambda m=m: plan_scenario(sc, [m]), repeat)
        print(f"  {m:<15} {t * 1e3:8.2f} {t / anchor:9.2f}")


def lane_obstacles(n: int, rng: np.random.Generator) -> np.ndarray:
    """n obstacles spread over the 40 m of lane a LiDAR sees around the robot (s = 10); none
    within 0.5 m of the robot itself (it is not standing in one)."""
    obs = np.stack([rng.uniform(-10.0, 30.0, n), rng.uniform(-1.6, 1.6, n)], axis=1)
    keep = np.hypot(obs[:, 0] - 10.0, obs[:, 1]) > 0.5
    return obs[keep]


def bench_ticks(repeat: int) -> None:
    rng = np.random.default_rng(1)
    p = PAPER_FIELD
    steps = int(round(LOOKAHEAD_M / p.step_m))
    start = np.array([10.0, 0.0])
    goal = (100.0, 0.0)
    print(
        f"\none controller tick: {LOOKAHEAD_M} m look-ahead ({steps} steps of {p.step_m} m), "
        f"median of {repeat}; anchor = the same method with 6 obstacles"
    )
    print(
        f"  {'method':<15} {'obstacles':>9} {'tick ms':>8} {'steps':>6} {'us/step':>8} "
        f"{'x anchor':>9} {'grid build ms':>14}"
    )
    for m in ("improved", "traditional", "improved-plus"):
        anchor = None
        for n in (6, 60, 600):
            obs = lane_obstacles(n, rng)
            n = len(obs)
            build = median_s(
                lambda obs=obs, m=m: FieldPlanner(m, p, 4.0, goal, obs, s_range=(5.0, 20.0)),
                max(3, repeat // 20),
            )
            fp = FieldPlanner(m, p, 4.0, goal, obs, s_range=(5.0, 20.0))
            done = fp.rollout(start, steps, 0.0, stop_at_goal=False, check_stall=False)
            t = median_s(
                lambda fp=fp: fp.rollout(start, steps, 0.0, stop_at_goal=False, check_stall=False),
                repeat,
            )
            anchor = anchor or t
            n_steps = len(done.path) - 1
            print(
                f"  {m:<15} {n:>9} {t * 1e3:8.3f} {n_steps:>6} {t / n_steps * 1e6:8.2f} "
                f"{t / anchor:9.2f} {build * 1e3:14.2f}"
                + ("" if n_steps == steps else f"   (stopped: {done.reason})")
            )
    print("  target: one tick with 60 obstacles under 0.5 ms median")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=200)
    a = ap.parse_args()
    bench_plans(max(5, a.repeat // 10))
    bench_ticks(a.repeat)


if __name__ == "__main__":
    main()

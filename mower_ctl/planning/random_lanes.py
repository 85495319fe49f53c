"""The randomized benchmark (beyond the paper): many random lanes, solvable ones only.

A lane is 20 m long and L = 4 m wide; start (0, d0) and goal (20, d0) with d0 uniform in
[-0.5, 0.5]; 4 to 10 obstacles with s in [2, 18], d in [-1.6, 1.6], centres at least 0.5 m
apart. A layout counts only when a grid search (0.05 m cells) finds a path that keeps 0.3 m
from every obstacle centre and 0.2 m inside the tree rows.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mower_base.messages import PlanResult
from mower_ctl.config.planner import ApfParams
from mower_ctl.planning.apf import REASONS, plan
from mower_ctl.planning.navgrid import solvable

LENGTH_M = 20.0
WIDTH_M = 4.0
OBSTACLE_RADIUS_M = 0.1


@dataclass(frozen=True, slots=True)
class Layout:
    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray  # (M, 2)


def random_layout(rng: np.random.Generator) -> Layout:
    d0 = rng.uniform(-0.5, 0.5)
    n = int(rng.integers(4, 11))
    obs: list[np.ndarray] = []
    while len(obs) < n:
        c = np.array([rng.uniform(2.0, 18.0), rng.uniform(-1.6, 1.6)])
        if all(np.hypot(*(c - o)) >= 0.5 for o in obs):
            obs.append(c)
    return Layout(np.array([0.0, d0]), np.array([LENGTH_M, d0]), np.array(obs))


def solvable_layouts(n: int, seed: int) -> tuple[list[Layout], int]:
    """The first ``n`` solvable layouts of the seed's stream, and how many were drawn."""
    rng = np.random.default_rng(seed)
    out: list[Layout] = []
    drawn = 0
    while len(out) < n:
        lay = random_layout(rng)
        drawn += 1
        if solvable(lay.start, lay.goal, lay.obstacles, WIDTH_M):
            out.append(lay)
    return out, drawn


@dataclass
class MethodStats:
    method: str
    runs: int = 0
    successes: int = 0
    reasons: Counter = field(default_factory=Counter)
    s_total_m: list[float] = field(default_factory=list)
    omega_max: list[float] = field(default_factory=list)
    min_clearance_m: list[float] = field(default_factory=list)

    def add(self, r: PlanResult) -> None:
        self.runs += 1
        self.reasons[r.reason] += 1
        if r.success:
            self.successes += 1
            self.s_total_m.append(r.s_total_m)
            self.omega_max.append(r.omega_max_deg_per_step)
            self.min_clearance_m.append(r.min_clearance_m)

    @property
    def success_rate(self) -> float:
        return self.successes / self.runs if self.runs else 0.0

    def as_dict(self) -> dict:
        mean = lambda v: float(np.mean(v)) if v else float("nan")  # noqa: E731
        return {
            "method": self.method,
            "runs": self.runs,
            "success_rate": self.success_rate,
            "reasons": {k: self.reasons.get(k, 0) for k in REASONS},
            "mean_s_total_m": mean(self.s_total_m),
            "mean_omega_max_deg_per_step": mean(self.omega_max),
            "min_clearance_m": float(np.min(self.min_clearance_m))
            if self.min_clearance_m
            else None,
        }


def run_benchmark(
    n: int,
    seed: int,
    methods: tuple[str, ...],
    params: ApfParams,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, MethodStats], int]:
    """Each method on ``n`` solvable lanes; ``progress(lanes done, n)`` after each lane."""
    layouts, drawn = solvable_layouts(n, seed)
    stats = {m: MethodStats(m) for m in methods}
    for k, lay in enumerate(layouts, 1):
        radii = np.full(len(lay.obstacles), OBSTACLE_RADIUS_M)
        for m in methods:
            stats[m].add(plan(m, params, WIDTH_M, lay.start, lay.goal, lay.obstacles, radii))
        if progress is not None:
            progress(k, len(layouts))
    return stats, drawn

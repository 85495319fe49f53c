"""Figures at the edge of the application (matplotlib is the optional ``plot`` extra)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mower_base.messages import PlanResult
from mower_ctl.config import Scenario

_COLOURS = {
    "improved": "tab:blue",
    "traditional": "tab:red",
    "traditional-m1": "tab:orange",
    "improved-plus": "tab:green",
}


def _matplotlib():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SystemExit("plots need matplotlib: pip install 'mower-ctl[plot]'") from exc
    return plt


def _save(plt, fig, out: str | Path) -> Path:
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_plans(scenario: Scenario, results: Sequence[PlanResult], out: str | Path) -> Path:
    """What the paper's Figures 6-11 show: rows, obstacles and their elliptic scopes, paths."""
    plt = _matplotlib()
    from matplotlib.patches import Circle, Ellipse

    p = scenario.planner
    half = scenario.row.width_m / 2.0
    s_lo = min(scenario.start[0], scenario.goal[0]) - 1.0
    s_hi = max(scenario.start[0], scenario.goal[0]) + 1.0
    fig, ax = plt.subplots(figsize=(11, 4.4))
    for d in (-half, half):
        ax.axhline(d, color="saddlebrown", lw=3, label="tree row" if d < 0 else None)
    ax.axhline(0.0, color="0.8", lw=0.8, ls=":")
    for i, ob in enumerate(scenario.obstacles):
        s0, d0 = ob.at
        ax.add_patch(
            Ellipse(
                (s0, d0),
                2 * p.rho0_m,
                2 * p.rho1,
                fill=False,
                ls="--",
                lw=0.7,
                color="0.5",
                label="repulsion scope" if i == 0 else None,
            )
        )
        ax.add_patch(Circle((s0, d0), ob.radius_m, color="k", label="obstacle" if i == 0 else None))
    for r in results:
        ax.plot(
            r.path[:, 0],
            r.path[:, 1],
            lw=1.4,
            color=_COLOURS.get(r.method),
            label=f"{r.method} ({r.reason}, {r.s_total_m:.2f} m)",
        )
    ax.plot(*scenario.start, "o", color="tab:purple", label="start")
    ax.plot(*scenario.goal, "*", ms=12, color="gold", mec="k", label="goal")
    ax.set_xlim(s_lo, s_hi)
    ax.set_ylim(-half - 0.3, half + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("s along the row (m)")
    ax.set_ylabel("d lateral (m)")
    ax.set_title(f"{scenario.name} ({scenario.planner_set})")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=4, fontsize=7)
    return _save(plt, fig, out)


def plot_sim_run(scenario: Scenario, summary: dict, out: str | Path) -> Path:
    """A simulated run: true path, fused path, offline reference, obstacles, trunks, rows."""
    plt = _matplotlib()
    from matplotlib.patches import Circle

    half = scenario.row.width_m / 2.0
    fig, ax = plt.subplots(figsize=(11, 4.4))
    w = scenario.world
    s_trees = [k * w.tree_spacing_m for k in range(int(w.row_length_m / w.tree_spacing_m) + 1)]
    for d in (-half, half):
        ax.axhline(d, color="saddlebrown", lw=0.8, alpha=0.5)
        for s in s_trees:
            ax.add_patch(Circle((s, d), w.trunk_radius_m, color="saddlebrown"))
    for i, ob in enumerate(scenario.obstacles):
        ax.add_patch(
            Circle(tuple(ob.at), ob.radius_m, color="k", label="obstacle" if i == 0 else None)
        )
    ref, true, fused = summary["_reference"], summary["_true_sd"], summary["_fused_sd"]
    ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:green", label="offline reference")
    ax.plot(true[:, 0], true[:, 1], color="tab:blue", label="true path")
    if len(fused):
        ax.plot(fused[:, 0], fused[:, 1], color="tab:orange", lw=0.8, label="fused pose")
    t_s = summary["_truth"].t_s
    for st in summary["stops"]:
        ax.plot(*true[int(np.argmin(np.abs(t_s - st["t_s"])))], "rx")
    ax.plot(*scenario.goal, "*", ms=12, color="gold", mec="k", label="goal")
    ax.set_xlim(
        min(scenario.start[0], scenario.goal[0]) - 1, max(scenario.start[0], scenario.goal[0]) + 1
    )
    ax.set_ylim(-half - 0.4, half + 0.4)
    ax.set_aspect("equal")
    ax.set_xlabel("s along the row (m)")
    ax.set_ylabel("d lateral (m)")
    ax.set_title(
        f"{scenario.name}: {summary['reason']}, max deviation {summary['max_deviation_m']:.3f} m"
    )
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=5, fontsize=7)
    return _save(plt, fig, out)

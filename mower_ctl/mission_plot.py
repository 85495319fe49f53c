"""The figure of a block's plan: boundary, headland room, keep-outs, trunks, passes, turns,
and (after a run) the mowed raster."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mower_ctl.mission.plan import MissionPlan
from mower_ctl.plot import _matplotlib, _save


def plot_plan(plan: MissionPlan, out: str | Path, mowed=None, path_xy=None) -> Path:
    plt = _matplotlib()
    m = plan.map
    fig, ax = plt.subplots(figsize=(9, 9))
    if mowed is not None:
        ax.imshow(
            mowed.image(),
            origin="lower",
            extent=mowed.extent(),
            cmap="Greens",
            vmin=0,
            vmax=2,
            alpha=0.6,
        )
    bx, by = m.boundary.polygon.exterior.xy
    ax.plot(bx, by, color="black", lw=1.5, label="boundary")
    for h in m.headlands:
        ax.fill(*h.polygon.exterior.xy, color="khaki", alpha=0.4)
    for k in m.keepouts:
        ax.fill(*k.polygon.exterior.xy, color="red", alpha=0.3)
    for r in m.rows:
        t = r.trees_enu_m
        ax.plot(*r.line_enu_m.T, color="saddlebrown", lw=0.6)
        ax.scatter(t[:, 0], t[:, 1], s=12, color="saddlebrown", zorder=3)
    for i, p in enumerate(plan.passes):
        (x0, y0, _), (x1, y1, _) = p.start_pose(), p.end_pose()
        ax.annotate(
            "", (x1, y1), (x0, y0), arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 0.8}
        )
        if i == 0:
            ax.text(x0, y0, "start", fontsize=7)
    colours = {"u-turn": "tab:green", "omega": "tab:orange", "pivot": "tab:red"}
    for t in plan.turns:
        ax.plot(t.poses[:, 0], t.poses[:, 1], color=colours[t.type], lw=0.8)
    for kind, c in colours.items():
        ax.plot([], [], color=c, label=kind)
    if path_xy is not None and len(path_xy):
        ax.plot(path_xy[:, 0], path_xy[:, 1], color="0.3", lw=0.5, label="driven")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(
        f"{Path(m.source).name}: {len(plan.passes)} passes, "
        f"non-working {plan.plan.non_working_m:.0f} m "
        f"(boustrophedon {plan.boustrophedon.non_working_m:.0f} m)"
    )
    _ = np
    return _save(plt, fig, out)

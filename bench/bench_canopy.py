"""A 100 m lane under a canopy at 1.0 m/s: row-relative fusion against GNSS-only, seed by seed.

    python bench/bench_canopy.py --seeds FIRST:LAST [--json]

Each seed is one canopy (sim_hw/canopy.py, ``seed``) over a free 100 m lane (trees every 2 m,
a 4 m lane, paper field 1's planner), driven twice in lockstep through the real drivers: with
the lane's trunk rows fitted and fused (the default) and with ``perception.row_fit.enabled``
off (GNSS only; the supervisor's lane hold then never applies). Printed per run and as the
worst over the seeds, against the simulator's truth:

- ``lateral_max_m``, ``lateral_rms_m``: the fused pose's lateral error in the lane, from the
  robot's first motion;
- ``heading_max_deg``: its heading error;
- ``along_end_m``: its error along the row where the run ended;
- ``map_lateral_max_m``: the map's own error at the robot's place as one fit sees it: the
  lane's two rows of trunks as they stand within the fit's range along the row
  (``perception.row_fit.max_range_m``), fitted by least squares (a common offset and a slope)
  against the map's lines. A fit measures the robot against those trunks, so a fit with a
  perfect sensor errs by minus that offset. A filter that carries what it learnt from the
  trunks behind may do better inside the lane; at the lane's start, where only the trunks
  ahead are in range, nothing can;
- ``rows_lateral_max_m``, ``rows_lateral_rms_m``: the lateral error measured against those
  standing trunks instead of the map's lines (the lateral error less the map's own): what the
  row-relative localization itself adds;
- ``within_2sigma_fraction``: the share of ticks whose lateral error lies within twice the
  pose's own sigma (its largest, ``sigma_xy_m``);
- ``start_lateral_m``: the lateral error while the robot stood at its start, before its
  first motion (1 cm): the first fix's, until the first scan's rows are fused; the figures
  above count from that motion;
- ``recovery_step_m``: the largest step of the fused pose between two ticks, over the whole
  run, the robot's standing start included (the lane ends
  inside the canopy in a single-lane scenario: the headland's return to RTK fixed is the
  missions' block, not measured here);
- ``completed``: the mission completed without collision or row crossing (the run's own
  ``success`` also wants the stop within the goal's tolerance); ``sim_s``: how long it took
  (GNSS-only slows to the degraded speed under float).

The trunks stand ``--scatter-m`` (default 0.05 m, 1 sigma east and north) off the places
the controller's map gives them, drawn from the seed (mower_base/scenario.World
``trunk_scatter_m``): rows laid out by tape and string are straight to "a few inches", GPS-guided
planting to about an inch, and a trunk leans and thickens off its planted point. ``--jobs N``
runs N seeds' runs at once (one process each; every run is lockstep, so the figures do not
depend on it). The fusion's defaults take a fit as new information only for its new trunks and
a float fix for its share of the float's correlation time (``fusion.rows_reuse_max`` 1000,
``fusion.untrusted_correlation_s`` 10 s, see docs/canopy.md); ``--independent`` takes each fit
and each fix as independent of the last (1 and 0 s, the defaults before 2026-12-25).

    python bench/bench_canopy.py --headland [--seeds FIRST:LAST]

The pose's step when RTK fixed returns at a headland: a generated block of two 4 m lanes of
30 m (mower_ctl/mission/blockgen.py) under a lighter canopy (``fixed_below`` 0.25: the sky
two metres past the row ends is open enough), driven whole (BlockRun). For every change of
the receiver from float (or worse) to RTK fixed, the largest step of the fused pose in the
second after it, less what the robot drove meanwhile (``recovery_step_m``; the issue's goal
is 2 cm), beside GNSS-only fusion on the same seed. About 3 minutes a run; a run is capped at
900 s simulated (its ``reason`` then says the block was not done).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mower_base.scenario import paper_scenario_path  # noqa: E402
from mower_ctl.config import load_config, load_scenario  # noqa: E402
from mower_ctl.sim import DEFAULT_CONFIG, SimRun  # noqa: E402
from sim_hw.world import KIND_TRUNK  # noqa: E402

LANE_M = 100.0
HEADLAND_CAP_S = 900.0  # simulated seconds a headland block may take
SPEED_MPS = 1.0
START_MOVED_M = 0.01  # the errors count once the robot has moved this far from its start


SCATTER_M = 0.05  # the trunks off their planned places, 1 sigma (see above)


def lane(seed: int, scatter_m: float):
    base = load_scenario(paper_scenario_path("paper_field_1"))
    world = dataclasses.replace(base.world, row_length_m=LANE_M + 2.0,
                                trunk_scatter_m=scatter_m, trunk_scatter_seed=seed)  # fmt: skip
    return dataclasses.replace(
        base, name=f"canopy lane {seed}", obstacles=(), goal=(LANE_M, 0.0), world=world,
        canopy={"seed": seed},
    )  # fmt: skip


INDEPENDENT = {"rows_reuse_max": 1.0, "untrusted_correlation_s": 0.0}  # --independent


def config(rows: bool, independent: bool = False):
    cfg = load_config(DEFAULT_CONFIG)
    r = dataclasses.replace
    fit = r(cfg.perception.row_fit, enabled=rows)
    return r(
        cfg,
        fusion=r(cfg.fusion, **INDEPENDENT) if independent else cfg.fusion,
        control=r(cfg.control, cruise_mps=SPEED_MPS),
        perception=r(cfg.perception, row_fit=fit),
    )


def pose_step_m(prev, p) -> float:
    """How far the fused pose jumped between two ticks, less what the robot drove."""
    moved = math.hypot(p.x_m - prev.x_m, p.y_m - prev.y_m)
    return abs(moved - abs(prev.speed_mps) * (p.stamp_s - prev.stamp_s))


def map_offsets_m(run, s_m: np.ndarray, range_m: float) -> np.ndarray:
    """At each truth place along the lane, the offset (m, left positive) of the lane's two
    trunk rows as they stand from the map's lines there: a least-squares offset and slope over
    the trunks within ``range_m`` along (see the module text)."""
    half = run.sc.row.width_m / 2.0
    sd = np.array([(o.s_m, o.d_m) for o in run.orchard.world.solids if o.kind == KIND_TRUNK])
    near = np.abs(np.abs(sd[:, 1]) - half) < 0.5 * half  # the lane's own rows
    s_t, e_t = sd[near, 0], sd[near, 1] - np.sign(sd[near, 1]) * half
    out = np.zeros(len(s_m))
    for k, s0 in enumerate(s_m):
        m = np.abs(s_t - s0) <= range_m
        a = np.column_stack([np.ones(int(m.sum())), s_t[m] - s0])
        out[k] = np.linalg.lstsq(a, e_t[m], rcond=None)[0][0]
    return out


def one(seed: int, rows: bool, scatter_m: float, independent: bool) -> dict:
    sc = lane(seed, scatter_m)
    run = SimRun(sc, config(rows, independent))
    poses = []
    run.ctl.add_frame_sink("poses", lambda f: poses.append(f.localized.pose))
    s = run.run()
    tr, frame = run.orchard.truth, run.orchard.frame
    # the robot stands at its start until the pose is good enough to drive on: the errors
    # count from its first motion (1 cm); the first fix's error before that is printed apart
    off = np.hypot(tr.sd[:, 0] - tr.sd[0, 0], tr.sd[:, 1] - tr.sd[0, 1])
    t_move = float(tr.t_s[np.argmax(off > START_MOVED_M)]) if (off > START_MOVED_M).any() else 0.0
    lat, head, along, sig, steps, standing, s_true = [], [], [], [], [], [0.0], []
    prev = None
    for p in poses:
        if not math.isfinite(p.sigma_xy_m):
            continue
        i = int(np.argmin(np.abs(tr.t_s - p.stamp_s)))
        s_est, d_est = frame.from_enu(p.x_m, p.y_m)
        if prev is not None:  # the whole run: the step when the first scan's rows fuse too
            steps.append(pose_step_m(prev, p))
        prev = p
        if p.stamp_s < t_move:
            standing.append(abs(float(d_est) - float(tr.sd[i, 1])))
            continue
        lat.append(float(d_est) - float(tr.sd[i, 1]))
        s_true.append(float(tr.sd[i, 0]))
        along.append(float(s_est) - float(tr.sd[i, 0]))
        head.append(math.degrees(math.remainder(p.yaw_rad - float(tr.yaw_rad[i]), 2 * math.pi)))
        sig.append(p.sigma_xy_m)
    lat_a = np.abs(np.array(lat))
    # a fit sees the robot against the standing trunks: its pose errs by minus their offset
    map_err = -map_offsets_m(run, np.array(s_true), run.cfg.perception.row_fit.max_range_m)
    rows_a = np.abs(np.array(lat) - map_err)
    return {
        "seed": seed,
        "fusion": "rows" if rows else "gnss_only",
        "lateral_max_m": float(lat_a.max()),
        "lateral_rms_m": float(math.sqrt(np.mean(lat_a**2))),
        "map_lateral_max_m": float(np.abs(map_err).max()),
        "rows_lateral_max_m": float(rows_a.max()),
        "rows_lateral_rms_m": float(math.sqrt(np.mean(rows_a**2))),
        "heading_max_deg": float(np.abs(head).max()),
        "along_end_m": float(abs(along[-1])),
        "within_2sigma_fraction": float(np.mean(lat_a <= 2.0 * np.array(sig))),
        "recovery_step_m": float(max(steps) if steps else 0.0),
        "start_lateral_m": float(max(standing)),  # standing, before its first motion
        "first_motion_s": t_move,
        # the mission completed (the sim's "success" also wants the stop within its goal
        # tolerance, which the float's along-row error may exceed: along_end_m says by how much)
        "completed": bool(
            s["stops"]
            and s["stops"][-1]["reason"] == "mission_complete"
            and not s["collisions"]
            and s["row_crossings"] == 0
        ),
        "reason": s["reason"],
        "collisions": len(s["collisions"]),
        "row_crossings": s["row_crossings"],
        "sim_s": float(s["sim_time_s"]),
        "float_share": s["fix_time_s"].get("rtk_float", 0.0) / max(1e-9, s["sim_time_s"]),
    }


def headland(seed: int, rows: bool, scatter_m: float, independent: bool) -> dict:
    from mower_ctl.mission.blockgen import BlockSpec, block_geojson
    from mower_ctl.mission.geomap import map_from_geojson
    from mower_ctl.mission.plan import plan_mission
    from mower_ctl.mission_sim import BlockRun

    cfg = config(rows, independent)
    spec = BlockSpec(lanes=2, lane_width_m=4.0, row_length_m=30.0, headland_m=6.0)
    plan = plan_mission(map_from_geojson(block_geojson(spec), "headland block"), cfg.mission,
                        cfg.drives.track_width_m)  # fmt: skip
    # capped: a fusion that loses the block (GNSS-only after a pose reset, at an obstacle
    # stop) would otherwise stand there for good; the row fit's runs end near 660 s
    run = BlockRun(plan, cfg, canopy={"seed": seed, "fixed_below": 0.25},
                   trunk_scatter=(scatter_m, seed), duration_s=HEADLAND_CAP_S)  # fmt: skip
    poses = []
    run.ctl.add_frame_sink("poses", lambda f: poses.append(f.localized.pose))
    s = run.run()
    returns = [c["t_s"] for c in s["fix_changes"] if c["mode"] == "rtk_fixed" and c["t_s"] > 1.0]
    worst = 0.0
    for prev, p in zip(poses, poses[1:], strict=False):
        if not (math.isfinite(prev.sigma_xy_m) and math.isfinite(p.sigma_xy_m)):
            continue
        if any(0.0 <= p.stamp_s - t <= 1.0 for t in returns):
            worst = max(worst, pose_step_m(prev, p))
    return {
        "seed": seed,
        "fusion": "rows" if rows else "gnss_only",
        "fixed_returns": len(returns),
        "recovery_step_m": worst,
        "float_share": s["fix_time_s"].get("rtk_float", 0.0) / max(1e-9, s["sim_time_s"]),
        "coverage": s["coverage_fraction"],
        "reason": s["reason"],
        "sim_s": float(s["sim_time_s"]),
    }


def each(fn, args) -> list[dict]:
    """``fn(seed, rows, scatter_m, independent)`` for every seed, row fit on then off,
    ``args.jobs`` at once."""
    todo = [
        (seed, rows, args.scatter_m, args.independent)
        for seed in args.seeds
        for rows in (True, False)
    ]
    if args.jobs <= 1:
        return [fn(*a) for a in todo]
    with ProcessPoolExecutor(args.jobs) as pool:
        return list(pool.map(fn, *zip(*todo, strict=True)))


def print_headland(args) -> int:
    runs = each(headland, args)
    if args.json:
        print(json.dumps({"runs": runs}, indent=1))
        return 0
    print(f"{'seed':>4} {'fusion':9s} {'fixed returns':>13s} {'recovery_step_m':>15s}"
          f" {'float':>5s} {'coverage':>8s} {'sim_s':>7s} reason")  # fmt: skip
    for r in runs:
        print(f"{r['seed']:4d} {r['fusion']:9s} {r['fixed_returns']:13d}"
              f" {r['recovery_step_m']:15.3f} {r['float_share']:5.2f} {r['coverage']:8.3f}"
              f" {r['sim_s']:7.1f} {r['reason']}")  # fmt: skip
    return 0


def seeds(text: str) -> range:
    a, _, b = text.partition(":")
    first, last = int(a), int(b or a)
    if not 0 <= first <= last:
        raise argparse.ArgumentTypeError(f"FIRST:LAST with 0 <= FIRST <= LAST (got {text!r})")
    return range(first, last + 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=seeds, default=range(1, 4), help="FIRST:LAST (default 1:3)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument(
        "--headland", action="store_true", help="the pose's step when RTK fixed returns"
    )
    ap.add_argument(
        "--scatter-m",
        type=float,
        default=SCATTER_M,
        help=f"the trunks off the map's places, 1 sigma (default {SCATTER_M})",
    )
    ap.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    ap.add_argument("--independent", action="store_true",
                    help="fusion takes each fit and each float fix as independent of the "
                    f"last: {INDEPENDENT}")  # fmt: skip
    args = ap.parse_args()
    if not 0.0 <= args.scatter_m <= 0.5 or args.jobs < 1:
        ap.error("--scatter-m within [0, 0.5] and --jobs at least 1")
    if args.headland:
        return print_headland(args)
    runs = each(one, args)
    keys = ("lateral_max_m", "lateral_rms_m", "map_lateral_max_m", "rows_lateral_max_m",
            "rows_lateral_rms_m", "heading_max_deg", "along_end_m",
            "recovery_step_m", "start_lateral_m", "first_motion_s", "sim_s")  # fmt: skip
    worst = {}
    for mode in ("rows", "gnss_only"):
        mine = [r for r in runs if r["fusion"] == mode]
        worst[mode] = {k: max(r[k] for r in mine) for k in keys}
        worst[mode]["within_2sigma_fraction"] = min(r["within_2sigma_fraction"] for r in mine)
        worst[mode]["completed"] = sum(r["completed"] for r in mine)
        worst[mode]["runs"] = len(mine)
    if args.json:
        print(json.dumps({"runs": runs, "worst": worst}, indent=1))
        return 0
    head = f"{'seed':>4} {'fusion':9s} " + " ".join(f"{k:>15s}" for k in keys)
    print(head + f" {'in 2 sigma':>10s} {'done':>5s} {'float':>5s} reason")
    for r in runs:
        vals = " ".join(f"{r[k]:15.3f}" for k in keys)
        print(f"{r['seed']:4d} {r['fusion']:9s} {vals} {r['within_2sigma_fraction']:10.3f}"
              f" {r['completed']!s:>5s} {r['float_share']:5.2f} {r['reason']}")  # fmt: skip
    for mode, w in worst.items():
        vals = " ".join(f"{w[k]:15.3f}" for k in keys)
        print(f"worst {mode:9s}{vals} {w['within_2sigma_fraction']:10.3f}"
              f" {w['completed']}/{w['runs']}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

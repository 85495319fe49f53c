"""``mower-ctl --sim --map FILE``: the whole block of a map, driven in lockstep.

The simulated orchard is built from the same map: trunks along every row at its spacing
(the missing ones left out) and, with ``--scenario``, the scenario's obstacles, placed in the
frame of the block's first lane (s along it from its start, d to the left; the scenario's
own row width bounds d). The controller drives the plan (mower_ctl/mission/drive.py); the
runner keeps, each step, the true outline against the boundary (a fence violation is an
entry of the outline outside it) and the blade's sweep while the true blade turns
(mower_ctl/mission/coverage.py). The summary has today's keys (``row_crossings`` is None:
a block has many rows, ``fence_violations`` says whether it left the block) and the block's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import shapely

from mower_base import cmdline
from mower_base.params import ConfigError
from mower_base.scenario import Datum, Row, Scenario, World
from mower_ctl.app import with_operator
from mower_ctl.config import Config, load_config, load_scenario
from mower_ctl.geo import RowFrame
from mower_ctl.mission.coverage import MowedRaster, mowable_area
from mower_ctl.mission.drive import BlockNavigator
from mower_ctl.mission.geomap import load_map
from mower_ctl.mission.plan import MissionPlan, plan_mission
from mower_ctl.mission_progress import ProgressWriter, load_progress, progress_path
from mower_ctl.sim import DEFAULT_CONFIG, DEFAULT_RIG, SimRun, check_record_path, exit_code, public
from sim_hw.rig import load_rig
from sim_hw.world import KIND_OBSTACLE, KIND_PERSON, KIND_TRUNK, OrchardWorld, Solid
from sim_hw.world import RowFrame as WorldFrame

TRUNK_HEIGHT_M = 2.5
PERSIST_EVERY_M = 0.2  # the progress is written when the robot moved this far
PERSIST_EVERY_S = 0.5  # or this long after the last record
BLADE_ON_RPM = 100.0  # the true blade turns: it cuts


def block_scenario(plan: MissionPlan, at: tuple[float, float, float] | None = None) -> Scenario:
    """The scenario the runner starts from: the first pass's frame, start and end; or, ``at``
    a pose (x, y, yaw: a resumed block's), a frame with the robot there."""
    p = plan.passes[0]
    lat, lon, h = plan.map.datum
    origin, bearing = p.frame.origin_enu_m, p.frame.bearing_deg
    start, goal = p.start_sd, p.end_sd
    if at is not None:
        origin, bearing = (at[0], at[1]), math.degrees(math.pi / 2 - at[2])
        start, goal = (0.0, 0.0), (1.0, 0.0)
    # plain floats: the scenario and the configuration built from it are dumped to YAML (a
    # recording's metadata), which takes no numpy scalars
    origin, bearing = (float(origin[0]), float(origin[1])), float(bearing)
    start, goal = (float(start[0]), float(start[1])), (float(goal[0]), float(goal[1]))
    world = World(
        datum=Datum(lat, lon, h),
        row_origin_enu_m=origin,
        row_bearing_deg=bearing % 360.0,
        tree_spacing_m=p.lane.right.tree_spacing_m,
        trunk_radius_m=p.lane.right.trunk_radius_m,
        row_length_m=max(p.lane.length_m, 1.0),
    )
    return Scenario(
        name=Path(plan.map.source).stem,
        row=Row(width_m=float(max(1.5, p.lane.width_m))),
        start=start,
        goal=goal,
        world=world,
    )


def block_world(plan: MissionPlan, sc: Scenario, obstacles=(), truth=None) -> OrchardWorld:
    """Every trunk of the map (or of ``truth``, a map of what truly stands there, for a test
    of a wrong map) and the obstacles (the first lane's frame) as the world."""
    f = RowFrame(sc.world.row_origin_enu_m, sc.world.row_bearing_deg)
    frame = WorldFrame(*f.origin_enu_m, f.bearing_deg, sc.row.width_m)
    lane0 = plan.lanes[0].frame
    solids = []
    for r in (truth or plan.map).rows:
        for x, y in r.trees_enu_m:
            s, d = f.to_row(x, y)
            solids.append(
                Solid(
                    float(x),
                    float(y),
                    r.trunk_radius_m,
                    0.0,
                    TRUNK_HEIGHT_M,
                    KIND_TRUNK,
                    False,
                    s,
                    d,
                )
            )
    for ob in obstacles:
        x, y = lane0.to_enu(*ob.at)
        s, d = f.to_row(x, y)
        kind = KIND_PERSON if ob.kind == "person" else KIND_OBSTACLE
        solids.append(Solid(x, y, ob.radius_m, 0.0, ob.height_m, kind, ob.shape == "box", s, d))
    return OrchardWorld(frame, solids, 0.0)


class BlockRun(SimRun):
    """A SimRun over a whole block: the plan's navigator, the map's orchard, the block's
    measures each step."""

    def __init__(
        self,
        plan: MissionPlan,
        cfg: Config,
        obstacles=(),
        state_dir: Path | None = None,
        resume: dict | None = None,
        truth=None,
        canopy=None,
        trunk_scatter: tuple[float, int] = (0.0, 0),
        **kw,
    ):
        """``state_dir``: where the progress is kept (mower_ctl/mission_progress.py);
        ``resume``: its record of an interrupted run (the robot stands at its pose);
        ``canopy``: a scenario's ``canopy:`` mapping, crowns over the block's trees for the
        simulated receiver (sim_hw/canopy.py); ``trunk_scatter``: (sigma in metres, seed), the
        simulated trunks off the map's places (mower_base/scenario.World)."""
        self.plan = plan
        self.resumed = resume
        at = tuple(resume["pose"]) if resume is not None and "pose" in resume else None
        sc = block_scenario(plan, at)
        sd_m, seed = trunk_scatter
        world = dataclasses.replace(sc.world, trunk_scatter_m=sd_m, trunk_scatter_seed=seed)
        sc = dataclasses.replace(sc, canopy=canopy, world=world)
        self.navigator: BlockNavigator | None = None

        def navigator(c: Config) -> BlockNavigator:
            self.navigator = BlockNavigator(c, plan, resume)
            return self.navigator

        m = cfg.mission
        kw.setdefault(
            "duration_s",
            60.0 + 3.0 * (plan.plan.working_m + plan.plan.non_working_m) / m.turn_speed_mps,
        )
        super().__init__(
            sc, cfg, world=block_world(plan, sc, obstacles, truth), navigator=navigator, **kw
        )
        lane0 = plan.lanes[0].frame
        margin = cfg.control.obstacle_inflation_m  # what the planner keeps from an obstacle
        discs = [(*lane0.to_enu(*o.at), o.radius_m + margin) for o in obstacles]
        self.obstacles_enu_m = [[round(x, 3), round(y, 3)] for x, y, _ in discs]
        self.raster = MowedRaster(
            plan, m.cut_width_m, mowable_area(plan, m.trunk_clearance_m, discs)
        )
        self.fence = plan.map.boundary.polygon
        fp = self.orchard.footprint
        self._corners = np.array(
            [
                (fp.front_m, fp.half_width_m),
                (fp.front_m, -fp.half_width_m),
                (-fp.rear_m, -fp.half_width_m),
                (-fp.rear_m, fp.half_width_m),
            ]
        )
        self.writer = ProgressWriter(progress_path(state_dir or self.tmp))
        self._persisted: dict | None = None
        self._aborted = False
        self.ctl.add_frame_sink("mission-progress", self._progress)
        self.first_motion_xy: tuple[float, float] | None = None
        self.fence_violations = 0
        self._outside = False
        self._last_xy: np.ndarray | None = None
        self.true_xy: list[tuple[float, float]] = []

    def _progress(self, frame) -> None:
        """The frame sink: the navigator's progress to the writer when it changed (another
        leg, 0.2 m along, 0.5 s); cleared on a completed block or an accepted abort."""
        nav, pose = self.navigator, frame.localized.pose if frame.localized else None
        for r in frame.results:
            if r.accepted and r.command in ("abort", "start"):
                self._aborted = r.command == "abort"  # a start begins the block anew
                if self._aborted:
                    self.writer.clear()
                    self._persisted = None
        if self._aborted or nav is None or pose is None or frame.guarded is None:
            return
        if nav.mission_done:
            if self._persisted is not None:
                self.writer.clear()
                self._persisted = None
            return
        rec = nav.snapshot(pose) | {
            "digest": self.plan.digest,
            "map": self.plan.map.source,
            "t_s": round(frame.t_s, 3),
        }
        last = self._persisted
        moved = last is None or math.dist(rec["pose"][:2], last["pose"][:2]) >= PERSIST_EVERY_M
        if (
            last is None
            or moved
            or (rec["leg"], rec["pass"]) != (last["leg"], last["pass"])
            or rec["t_s"] - last["t_s"] >= PERSIST_EVERY_S
        ):
            self.writer.offer(rec)
            self._persisted = rec

    def close(self) -> None:
        super().close()
        self.writer.close()

    def _advance(self, dt_s: float) -> None:
        super()._advance(dt_s)
        v = self.orchard.vehicle
        xy = np.array([v.x_m, v.y_m])
        if self.first_motion_xy is None and abs(v.speed_mps) > 0.05:
            self.first_motion_xy = (float(xy[0]), float(xy[1]))
        c, s = math.cos(v.yaw_rad), math.sin(v.yaw_rad)
        pts = xy + self._corners @ np.array([[c, s], [-s, c]])
        outside = not shapely.contains_xy(self.fence, pts[:, 0], pts[:, 1]).all()
        if outside and not self._outside:
            self.fence_violations += 1
        self._outside = outside
        if self._last_xy is not None and self.orchard.drives.blade_rpm() > BLADE_ON_RPM:
            self.raster.sweep(np.vstack([self._last_xy, xy]))
        self._last_xy = xy
        self.true_xy.append((float(xy[0]), float(xy[1])))

    def summary(self) -> dict:
        s = super().summary()
        nav = self.navigator
        done = nav.passes_done if nav is not None else []
        planned = len(self.plan.passes)
        times = nav.turn_times_s if nav is not None else []
        errors = nav.handover_errors if nav is not None else []
        gaps = self.raster.gaps(self.cfg.mission.gap_report_m)
        skipped = planned - len(set(done))
        success = (
            nav is not None
            and nav.mission_done
            and not s["collisions"]
            and self.fence_violations == 0
            and skipped == 0
        )
        if success:
            reason = "success"
        elif s["collisions"]:
            reason = "collision"
        elif self.fence_violations:
            reason = "fence_violation"
        elif nav is not None and nav.row_end_mismatch:
            reason = "stopped: row_end_mismatch"
        elif s["reason"].startswith(("fault", "stopped")):
            reason = s["reason"]
        else:
            reason = "block_not_done"
        s.update(
            success=success,
            reason=reason,
            row_crossings=None,
            map=self.plan.map.source,
            passes_planned=planned,
            passes_driven=len(done),
            passes_repeated=len(done) - len(set(done)),
            passes_skipped=skipped,
            coverage_fraction=round(self.raster.coverage_fraction, 5),
            largest_gap_m=round(self.raster.largest_gap_m(), 3),
            gaps=[
                {
                    "x_m": round(g.x_m, 2),
                    "y_m": round(g.y_m, 2),
                    "width_m": round(g.width_m, 2),
                    "area_m2": round(g.area_m2, 3),
                }
                for g in gaps
            ],
            fence_violations=self.fence_violations,
            obstacles_enu_m=self.obstacles_enu_m,
            # a touch-up leg ends in its planned turn: counted here, timed apart
            turns=len(times) + (len(nav.touch_up_times_s) if nav is not None else 0),
            turn_time_median_s=round(statistics.median(times), 3) if times else None,
            touch_ups=len(nav.touch_ups_m) if nav is not None else 0,
            touch_up_m=round(sum(nav.touch_ups_m), 2) if nav is not None else 0.0,
            touch_ups_unfit=nav.touch_ups_unfit if nav is not None else 0,
            touch_up_replans=nav.touch_up_replans if nav is not None else 0,
            handovers_misaligned=nav.handovers_misaligned if nav is not None else 0,
            handover_lateral_max_m=round(max((e[0] for e in errors), default=0.0), 3),
            handover_heading_max_deg=round(max((e[1] for e in errors), default=0.0), 2),
            turn_tracking_max_m=round(nav.turn_tracking_max_m, 3) if nav is not None else 0.0,
            detours=nav.detours if nav is not None else 0,
            row_end_mismatch=nav.row_end_mismatch if nav is not None else None,
            resumed=self.resumed is not None,
            resumed_from=None
            if self.resumed is None
            else {k: self.resumed.get(k) for k in ("leg", "pass", "s_m", "turn_fraction", "pose")},
            first_motion_from_persisted_m=self._first_motion_offset(),
            progress_file=str(self.writer.path),
            non_working_planned_m=round(self.plan.plan.non_working_m, 3),
            headland_depth_m=round(
                max((t.headland_depth_m for t in self.plan.turns), default=0.0), 3
            ),
        )
        s["_raster"] = self.raster
        s["_true_xy"] = np.array(self.true_xy).reshape(-1, 2)
        return s

    def _first_motion_offset(self) -> float | None:
        if self.resumed is None or self.first_motion_xy is None or "pose" not in self.resumed:
            return None
        return round(math.dist(self.first_motion_xy, self.resumed["pose"][:2]), 3)


def write_outputs(plan: MissionPlan, summary: dict, png: str | Path) -> tuple[Path, Path]:
    """The figure (plan, mowed raster, driven path) and the coverage GeoJSON beside it."""
    from mower_ctl.mission_plot import plot_plan

    raster = summary["_raster"]
    out = plot_plan(plan, png, mowed=raster, path_xy=summary["_true_xy"])
    gj = Path(png).with_suffix(".coverage.geojson")
    gj.write_text(json.dumps(raster.geojson(0.0)) + "\n", encoding="utf-8")
    return out, gj


def run_block_cli(args) -> int:
    """``mower-ctl --sim --map FILE [--scenario FILE] ...``; exit 2 for a bad map, file or
    flag, else 0 when the block was done cleanly (sim.exit_code of the summary)."""
    unsupported = [
        f
        for f, v in (
            ("--fault", args.fault),
            ("--ntrip", args.ntrip),
            ("--reset-at", args.reset_at),
        )
        if v
    ]
    if unsupported:
        print(f"mower-ctl: --map: not with {', '.join(unsupported)} yet", file=sys.stderr)
        return cmdline.EXIT_BAD_USAGE
    try:
        cfg = with_operator(load_config(args.config or DEFAULT_CONFIG), args.broker, args.robot_id)
        if cfg.mission.allow_pivot:
            raise ConfigError(["mission.allow_pivot: the simulated block drives no pivot turns"])
        plan = plan_mission(load_map(args.map), cfg.mission, cfg.drives.track_width_m)
        scenario = load_scenario(args.scenario) if args.scenario else None
        obstacles = scenario.obstacles if scenario is not None else ()
        rig = load_rig(args.rig or DEFAULT_RIG)
        state_dir = Path(args.state_dir) if args.state_dir else None
        resume = (
            load_progress(progress_path(state_dir), plan.digest, len(plan.passes))
            if state_dir
            else None
        )
        check_record_path(args.record)
    except (ConfigError, ValueError) as exc:
        print(f"mower-ctl: {exc}", file=sys.stderr, flush=True)
        return cmdline.EXIT_BAD_USAGE
    run = BlockRun(
        plan,
        cfg,
        obstacles,
        state_dir=state_dir,
        resume=resume,
        canopy=scenario.canopy if scenario is not None else None,
        wait_start=args.wait_start,
        commands=tuple(args.command_at or ()),
        rig=rig,
        realtime=args.realtime,
        speedup=args.speedup,
        **({"duration_s": args.duration} if args.duration else {}),
        record=Path(args.record) if args.record else None,
        status=lambda line: print(line, flush=True),
    )
    t0 = time.monotonic()
    summary = run.run()
    s = public(summary)
    print(
        f"{s['map']}: {'SUCCESS' if s['success'] else 'FAILED'} ({s['reason']}); passes "
        f"{s['passes_driven']}/{s['passes_planned']} (repeated {s['passes_repeated']}, skipped "
        f"{s['passes_skipped']}), turns {s['turns']} (median {s['turn_time_median_s']} s), "
        f"coverage {100 * s['coverage_fraction']:.1f} %, largest gap {s['largest_gap_m']} m, "
        f"collisions {len(s['collisions'])}, fence violations {s['fence_violations']}; sim "
        f"{s['sim_time_s']:.0f} s in {time.monotonic() - t0:.0f} s wall",
        flush=True,
    )
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(s, indent=2) + "\n")
    if args.plot:
        png, gj = write_outputs(plan, summary, args.plot)
        print(f"plot: {png}; coverage: {gj}")
    return exit_code(s)

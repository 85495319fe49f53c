"""Rules that span sections, checked when a file is loaded (``load_config``, scenarios).

Each rule returns problems in the schema's style, ``<key.path>: <what is allowed> (got
<value>)`` (the loader prefixes the file). They are load-time checks, not ``__post_init__``:
code and tests may still build a deliberately inconsistent configuration with
``dataclasses.replace`` (a blind LiDAR, to test the runtime check that catches one).

What they guarantee, with the numbers below:
- a plan and a controller tick finish in bounded time and memory: the planner's navigation
  grids and perception's clustering grid have a bounded number of cells (the cell counts
  follow ``mower_ctl.planning.navgrid.Grid.covering`` and ``perception.perceive``; tests
  compare them), a rollout a bounded number of steps;
- the LiDAR can see what the supervisor relies on: the lowest ring meets the ground inside
  the range limits, the range and the perception ROI cover the safety zones, and a person
  fits between the ground threshold and the height limit.
"""

from __future__ import annotations

import math
from typing import Any

from mower_base.params import short
from mower_ctl.config.lidar import cluster_grid_shape, lowest_beam_ground_hit_m
from mower_ctl.config.planner import PLUS_HARD_CLEARANCE_M

# The offline plan (``mower-ctl plan``) covers the whole way from start to goal: a 1000 m row
# 8 m wide in 5 cm cells is 3.2 M cells; each costs about 500 bytes while Dijkstra runs
# (1.6 M cells: 0.8 GB, 3 s on the reference machine).
PLAN_MAX_GRID_CELLS = 4_000_000
# The controller rebuilds its window grid inside the 50 Hz loop (the shipped 32 m x 3.3 m
# window in 5 cm cells: 43 k cells, about 40 ms): at most about half a second a rebuild.
CONTROL_MAX_GRID_CELLS = 500_000
# Steps of one offline rollout (planner.max_length_factor x straight length / step_m).
PLAN_MAX_STEPS = 500_000
# Steps of the controller's rollout, every tick (control.lookahead_m / step_m).
CONTROL_MAX_ROLLOUT_STEPS = 1000
# The clustering grid of one scan (perception.perceive: the ROI in cluster_cell_m cells),
# labelled every scan within the perception task's 12 ms (1 M cells: about 9 ms).
PERCEPTION_MAX_CLUSTER_CELLS = 1_000_000
# Room the robot's centre has across a lane once the rows move in by its half width.
MIN_LANE_M = 0.6
# How much wider than the stop zone's band the planner inflates obstacles: a perceived disc
# and the fused pose are each off by centimetres, and a path planned at the band's edge
# puts the obstacle's points in it.
MIN_BAND_MARGIN_M = 0.05
# A person must be visible between the ground threshold and the height limit.
PERSON_BAND_M = 1.0
# The LiDAR's top above its optical centre (lidar.mount.z_m), with a margin: the VLP-16's
# housing is 71.7 mm tall, its centre about 38 mm above the base.
LIDAR_TOP_M = 0.05
# perception.overhead_m at least this above a person's lowest height.
PERSON_OVERHEAD_MARGIN_M = 0.1

# The controller's window (mower_ctl.control.ReferencePlanner): this far behind the robot,
# lookahead plus this margin plus a metre ahead at least, and a metre beyond a goal inside.
_WINDOW_BEHIND_M = 2.0
_WINDOW_MARGIN_M = 3.0


def navigation_grid_cells(length_m: float, width_m: float, cell_m: float) -> int:
    """Cells of a navigation grid over ``length_m`` x ``width_m`` (navgrid.Grid.covering)."""
    return (math.floor(length_m / cell_m) + 1) * (math.floor(width_m / cell_m) + 1)


def cluster_grid_cells(per: Any) -> int:
    """Cells of perception's clustering grid (the shape ``perception.perceive`` makes)."""
    nx, ny = cluster_grid_shape(per)
    return nx * ny


def plan_steps(max_length_factor: float, length_m: float, step_m: float) -> int:
    """The step limit of an offline rollout (``mower_ctl.planning.apf.max_steps_for``)."""
    return int(math.ceil(max_length_factor * length_m / step_m)) + 50


def controller_window_m(control: Any) -> float:
    """The longest s range of the controller's navigation grid window."""
    ahead = max(control.horizon_m, control.lookahead_m + _WINDOW_MARGIN_M + 1.0)
    return _WINDOW_BEHIND_M + ahead + 2.0  # + 1 m either side around a goal inside it


# ------------------------------------------------------------------ the controller


def control_problems(cfg: Any, row_width_m: float, row_width_key: str) -> list[str]:
    """Planner set, lane, navigation grid and rollout of the controller (``cfg``: a Config)
    in a row ``row_width_m`` wide (given by ``row_width_key``)."""
    c = cfg.control
    if c.planner_set not in cfg.planner:
        names = ", ".join(sorted(cfg.planner))
        return [
            f"control.planner_set: must name a set of the planner section: {names} "
            f"(got {short(c.planner_set)})"
        ]
    p = cfg.planner[c.planner_set]
    out = []
    lane = row_width_m - 2.0 * c.half_width_m
    if lane < MIN_LANE_M:
        out.append(
            f"control.half_width_m: must leave a lane of at least {MIN_LANE_M} m in the "
            f"{row_width_m:g} m row of {row_width_key}: <= "
            f"{(row_width_m - MIN_LANE_M) / 2.0:g} (got {c.half_width_m:g})"
        )
        return out
    if c.method == "improved-plus":
        window = controller_window_m(c)
        cells = navigation_grid_cells(window, lane, p.plus_grid_m)
        if cells > CONTROL_MAX_GRID_CELLS:
            out.append(
                f"planner.{c.planner_set}.plus_grid_m: the controller's navigation grid "
                f"({window:g} m of control.horizon_m/lookahead_m x the {lane:g} m lane) "
                f"must have at most {CONTROL_MAX_GRID_CELLS} cells "
                f"(got {p.plus_grid_m:g}: {cells} cells)"
            )
    if c.obstacle_inflation_m < c.half_width_m:
        out.append(
            "control.obstacle_inflation_m: must be at least control.half_width_m = "
            f"{c.half_width_m:g}, the robot's half width (got {c.obstacle_inflation_m:g})"
        )
    band = cfg.safety.stop_zone.half_width_m
    grid = PLUS_HARD_CLEARANCE_M if c.method == "improved-plus" else 0.0
    if c.obstacle_inflation_m + grid < band + MIN_BAND_MARGIN_M:
        beyond = f" (+ the navigation grid's {grid:g} m of {c.method})" if grid else ""
        out.append(
            f"control.obstacle_inflation_m: the planner's clearance from an obstacle{beyond} "
            f"must exceed safety.stop_zone.half_width_m = {band:g} by at least "
            f"{MIN_BAND_MARGIN_M:g} m, or its paths pass obstacles inside the band the "
            f"supervisor stops for: >= {band + MIN_BAND_MARGIN_M - grid:g} "
            f"(got {c.obstacle_inflation_m:g})"
        )
    steps = math.ceil(c.lookahead_m / p.step_m)
    if steps > CONTROL_MAX_ROLLOUT_STEPS:
        out.append(
            f"control.lookahead_m: at most {CONTROL_MAX_ROLLOUT_STEPS} steps of "
            f"planner.{c.planner_set}.step_m = {p.step_m:g} m every tick: "
            f"<= {CONTROL_MAX_ROLLOUT_STEPS * p.step_m:g} (got {c.lookahead_m:g})"
        )
    return out


def mission_problems(cfg: Any) -> list[str]:
    """Row passes given in the row frame lie inside the site's row (WGS84 ends are resolved
    through the datum when the controller starts)."""
    out = []
    length, half = cfg.site.row_length_m, cfg.mission.row_width_m / 2.0
    for i, p in enumerate(cfg.mission.passes):
        for key in ("start", "end"):
            sd = getattr(p, key)
            if sd is not None and not (0.0 <= sd[0] <= length and abs(sd[1]) < half):
                out.append(
                    f"mission.passes[{i}].{key}: must lie inside the row, 0 <= s <= "
                    f"site.row_length_m = {length:g} and |d| < mission.row_width_m / 2 = "
                    f"{half:g} (got {list(sd)})"
                )
    m = cfg.mission
    if m.inner_wheel_min_mps >= m.turn_speed_mps:
        out.append(
            "mission.inner_wheel_min_mps: must be below mission.turn_speed_mps = "
            f"{m.turn_speed_mps:g} (got {m.inner_wheel_min_mps:g})"
        )
    if m.pass_overrun_m < cfg.control.goal_tolerance_m:
        out.append(
            "mission.pass_overrun_m: must be at least control.goal_tolerance_m = "
            f"{cfg.control.goal_tolerance_m:g} (a pass ends that early; got {m.pass_overrun_m:g})"
        )
    if m.edge_overlap_m >= m.trunk_clearance_m:
        out.append(
            "mission.edge_overlap_m: must be below mission.trunk_clearance_m = "
            f"{m.trunk_clearance_m:g} (got {m.edge_overlap_m:g})"
        )
    if m.overlap_m >= m.cut_width_m:
        out.append(
            f"mission.overlap_m: must be below mission.cut_width_m = {m.cut_width_m:g} "
            f"(got {m.overlap_m:g})"
        )
    return out


# ------------------------------------------------------------------ the LiDAR


def _zones(safety: Any) -> tuple[tuple[str, Any], ...]:
    return (
        ("safety.stop_zone", safety.stop_zone),
        ("safety.slow_zone", safety.slow_zone),
        ("safety.intrusion_zone", safety.intrusion_zone),
    )


def lidar_problems(cfg: Any) -> list[str]:
    """The LiDAR's range limits, mount and perception against what safety relies on."""
    lid, per, mount = cfg.lidar, cfg.perception, cfg.lidar.mount
    out = []
    if lid.min_range_m >= lid.max_range_m:
        out.append(
            f"lidar.min_range_m: must be < lidar.max_range_m = {lid.max_range_m:g} "
            f"(got {lid.min_range_m:g})"
        )
    near = cfg.safety.stop_zone.x_min_m
    if lid.min_range_m > near:
        out.append(
            f"lidar.min_range_m: must not exceed the distance to the stop zone's near edge, "
            f"safety.stop_zone.x_min_m = {near:g} (got {lid.min_range_m:g})"
        )
    hit = lowest_beam_ground_hit_m(lid.model, mount)
    if hit is None:
        out.append(
            f"lidar.mount.pitch_deg: the lowest beam of the {lid.model} must descend to the "
            f"ground ahead (got {mount.pitch_deg:g} with z_m {mount.z_m:g})"
        )
    else:
        slant, ground = hit
        if not lid.min_range_m <= slant <= lid.max_range_m:
            out.append(
                f"lidar.min_range_m, lidar.max_range_m: the lowest beam of the {lid.model} "
                f"meets the ground {slant:.2f} m from the sensor (lidar.mount z_m "
                f"{mount.z_m:g}, pitch_deg {mount.pitch_deg:g}); the range limits must "
                f"contain it (got [{lid.min_range_m:g}, {lid.max_range_m:g}])"
            )
        if slant > per.visible_max_ground_range_m:
            # every other ring meets the ground farther: none can prove the scan sees
            # (mower_ctl.visibility.proof_rings), so every scan would count as blind
            out.append(
                f"perception.visible_max_ground_range_m: the lowest beam of the {lid.model} "
                f"meets the ground {slant:.2f} m from the sensor; a scan proves it sees by "
                f"rings that meet it within this: >= {slant:.2f} "
                f"(got {per.visible_max_ground_range_m:g})"
            )
        x_hit = mount.x_m + ground
        if ground < per.min_range_m or x_hit > per.roi_x_max_m:
            out.append(
                f"perception.min_range_m, perception.roi_x_max_m: the lowest beam meets the "
                f"ground {ground:.2f} m ahead of the sensor (x = {x_hit:.2f} m); perception "
                f"must keep it (got min_range_m {per.min_range_m:g}, roi_x_max_m "
                f"{per.roi_x_max_m:g})"
            )
    offset = math.hypot(mount.x_m, mount.y_m)
    for key, z in _zones(cfg.safety):
        # any point of a corridor of path length x_max_m lies within x_max_m + half_width_m
        # of the vehicle's reference point
        reach = math.hypot(z.x_max_m + z.half_width_m + offset, mount.z_m)
        if lid.max_range_m < reach:
            out.append(
                f"lidar.max_range_m: must reach the far edge of {key} ({reach:.2f} m from "
                f"the sensor) (got {lid.max_range_m:g})"
            )
        box = (z.x_min_m, z.x_max_m, -z.half_width_m, z.half_width_m)
        roi = (per.roi_x_min_m, per.roi_x_max_m, per.roi_y_min_m, per.roi_y_max_m)
        if not (roi[0] <= box[0] and box[1] <= roi[1] and roi[2] <= box[2] and box[3] <= roi[3]):
            out.append(
                f"perception.roi_*: the region of interest must contain {key}, x "
                f"[{box[0]:g}, {box[1]:g}] y [{box[2]:g}, {box[3]:g}] "
                f"(got x [{roi[0]:g}, {roi[1]:g}] y [{roi[2]:g}, {roi[3]:g}])"
            )
    cells = cluster_grid_cells(per)
    if cells > PERCEPTION_MAX_CLUSTER_CELLS:
        out.append(
            f"perception.cluster_cell_m: the clustering grid over the region of interest "
            f"({per.roi_x_max_m - per.roi_x_min_m:g} m x {per.roi_y_max_m - per.roi_y_min_m:g} m)"
            f" must have at most {PERCEPTION_MAX_CLUSTER_CELLS} cells "
            f"(got {per.cluster_cell_m:g}: {cells} cells)"
        )
    band = per.max_height_m - per.ground_threshold_m
    if band < PERSON_BAND_M:
        out.append(
            f"perception.max_height_m: must exceed perception.ground_threshold_m = "
            f"{per.ground_threshold_m:g} by at least {PERSON_BAND_M:g} m, a band in which a "
            f"person is seen: >= {per.ground_threshold_m + PERSON_BAND_M:g} "
            f"(got {per.max_height_m:g})"
        )
    elif per.person_min_height_m >= per.max_height_m:
        # a cluster is no taller than its highest point kept: no person could ever be one
        out.append(
            f"perception.person_min_height_m: must be < perception.max_height_m = "
            f"{per.max_height_m:g}, points higher are dropped (got {per.person_min_height_m:g})"
        )
    else:
        out += _overhead_problems(per, mount)
    return out


def _overhead_problems(per: Any, mount: Any) -> list[str]:
    """perception.overhead_m above the vehicle's top by the ground fit's error, and below the
    height limit."""
    top = mount.z_m + LIDAR_TOP_M + per.ground_threshold_m
    over = per.overhead_m
    if over <= 0:
        return []
    if over < top:
        return [
            f"perception.overhead_m: must be at least the LiDAR's top, lidar.mount.z_m + "
            f"{LIDAR_TOP_M:g}, plus perception.ground_threshold_m (how far the fitted ground "
            f"may be off) = {top:g}: lower, what the vehicle's top meets may be taken to pass "
            f"over it (got {over:g})"
        ]
    if over < per.person_min_height_m + PERSON_OVERHEAD_MARGIN_M:
        return [
            f"perception.overhead_m: must be at least perception.person_min_height_m + "
            f"{PERSON_OVERHEAD_MARGIN_M:g} = {per.person_min_height_m + PERSON_OVERHEAD_MARGIN_M:g}"
            f": a person near the robot keeps the returns that make a person below it "
            f"(got {over:g})"
        ]
    if over > per.max_height_m:
        return [
            f"perception.overhead_m: must not exceed perception.max_height_m = "
            f"{per.max_height_m:g}, above which returns are dropped anyway (got {over:g})"
        ]
    return []


def config_problems(cfg: Any) -> list[str]:
    """Every cross-section rule of a controller configuration loaded from a file."""
    return (
        control_problems(cfg, cfg.mission.row_width_m, "mission.row_width_m")
        + mission_problems(cfg)
        + lidar_problems(cfg)
    )


def run_problems(cfg: Any, scenario: Any) -> list[str]:
    """The rules for a configuration run on a scenario's lane (``mower-ctl --sim``: the
    scenario's row width and row pass replace the mission's)."""
    return control_problems(cfg, scenario.row.width_m, "the scenario's row.width_m")


# ------------------------------------------------------------------ a scenario


def planner_problems(sc: Any) -> list[str]:
    """The offline plan's grid and rollout of a scenario bounded (its planner resolved)."""
    out = []
    half = sc.row.width_m / 2.0
    p = sc.planner
    span = abs(sc.goal[0] - sc.start[0]) + 4.0  # plan(): 2 m beyond either end
    cells = navigation_grid_cells(span, 2.0 * half, p.plus_grid_m)
    if cells > PLAN_MAX_GRID_CELLS:
        out.append(
            f"planner.plus_grid_m: the plan's navigation grid ({span:g} m x {2 * half:g} m) "
            f"must have at most {PLAN_MAX_GRID_CELLS} cells (got {p.plus_grid_m:g}: {cells} "
            "cells)"
        )
    length_m = math.dist(sc.start, sc.goal)
    steps = plan_steps(p.max_length_factor, length_m, p.step_m)
    if steps > PLAN_MAX_STEPS:
        out.append(
            f"planner.max_length_factor: a rollout of {length_m:.1f} m x max_length_factor / "
            f"step_m {p.step_m:g} m must have at most {PLAN_MAX_STEPS} steps "
            f"(got {p.max_length_factor:g}: {steps} steps)"
        )
    return out


def prefixed(source: str, problems: list[str], path: str = "") -> list[str]:
    """Problems as ConfigError lines of ``source`` (optionally under a key path)."""
    return [f"{source}: {path + '.' if path else ''}{line}" for line in problems]

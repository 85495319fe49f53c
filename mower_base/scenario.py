"""Scenario files (config/scenarios/*.yaml): a lane, start, goal, obstacles, the paper's numbers.

Coordinates are the row frame (s along the row, d lateral, metres; docs/architecture.md). The
optional ``world`` part places the lane on the Earth for the simulator.

The file format is shared by the world (``sim_hw``) and the controller, so it lives on the
ground floor; its ``planner`` entry is the controller's (a set name or the planner's own
parameters): this module keeps it as given, and ``mower_ctl.config.scenario`` resolves it
into the planner's typed section through ``resolve_planner``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mower_base.params import ConfigError, build, load_yaml, param, short


def _config_dir() -> Path:
    """The shipped configuration: $MOWER_CTL_CONFIG_DIR, the source tree's config/ (editable
    installs and checkouts), or /etc/mower-ctl where `make install` puts it."""
    env = os.environ.get("MOWER_CTL_CONFIG_DIR")
    if env:
        return Path(env)
    tree = Path(__file__).resolve().parents[1] / "config"
    return tree if tree.is_dir() else Path("/etc/mower-ctl")


CONFIG_DIR = _config_dir()
SCENARIO_DIR = CONFIG_DIR / "scenarios"
MAX_ROW_LENGTH_M = 1000.0  # the longest row; row-frame coordinates lie within +-this
MAX_OBSTACLES = 500  # obstacles of one scenario (the paper's have 4 or 6)
PAPER_SCENARIOS = (
    "paper_sim_1",
    "paper_sim_2",
    "paper_sim_3",
    "paper_field_1",
    "paper_field_2",
    "paper_field_3",
)


@dataclass(frozen=True, slots=True)
class Row:
    width_m: float = param(
        4.0, ge=1.5, le=20, doc="L: tree rows at d = +-width/2 (a lane for the robot inside)"
    )


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    at: tuple[float, float] = param(
        ge=-MAX_ROW_LENGTH_M, le=MAX_ROW_LENGTH_M, doc="centre (s, d) in metres"
    )
    radius_m: float = param(0.1, gt=0, le=5)
    height_m: float = param(1.0, gt=0, le=10)
    shape: str = param("cylinder", choices=("cylinder", "box"), doc="box: square of side 2 r")
    kind: str = param(
        "object", choices=("object", "person"), doc="person: the simulator's truth tracks it"
    )
    walk_mps: float = param(
        0.0, ge=-3, le=3, doc="a person walking along the row from `at` (s per second, + or -)"
    )


@dataclass(frozen=True, slots=True)
class PaperResult:
    success: bool = param()
    s_total_m: float = param(gt=0, le=10_000)
    omega_max: float = param(ge=0, le=180, doc="degrees per planning step")
    vf: float | None = param(None, ge=0, le=1000)


@dataclass(frozen=True, slots=True)
class Datum:
    lat_deg: float = param(ge=-90, le=90)
    lon_deg: float = param(ge=-180, le=180)
    alt_m: float = param(0.0, ge=-500, le=9000)


@dataclass(frozen=True, slots=True)
class World:
    datum: Datum = param(default_factory=lambda: Datum(36.2, 117.1, 150.0))
    row_origin_enu_m: tuple[float, float] = param((0.0, 0.0), ge=-1e5, le=1e5, doc="from the datum")
    row_bearing_deg: float = param(0.0, ge=-360, le=360, doc="+s direction, clockwise from north")
    tree_spacing_m: float = param(2.0, gt=0.2, le=20)
    trunk_radius_m: float = param(0.1, gt=0, le=1)
    row_length_m: float = param(25.0, gt=0, le=MAX_ROW_LENGTH_M)
    missing_left: tuple[int, ...] = param(
        (), ge=0, le=100_000, max_items=10_000,
        doc="trees absent from the left row (d = +L/2): indices from the one at s = 0",
    )  # fmt: skip
    missing_right: tuple[int, ...] = param(
        (), ge=0, le=100_000, max_items=10_000, doc="the same for the right row (d = -L/2)"
    )
    ground_slope_deg: float = param(0.0, ge=-20, le=20, doc="slope along +s")
    trunk_scatter_m: float = param(
        0.0, ge=0, le=0.5,
        doc="the simulated trunks stand this far off their planned places (1 sigma, east and "
        "north); the map keeps the planned places",
    )  # fmt: skip
    trunk_scatter_seed: int = param(0, ge=0, le=2**32 - 1, doc="the trunks' scatter stream")


@dataclass(frozen=True, slots=True)
class CanopyParams:
    """The scenario's ``canopy`` section (absent: open sky everywhere)."""

    crown_radius_m: float = param(1.2, gt=0, le=10, doc="horizontal radius of a tree's crown")
    crown_base_m: float = param(
        1.2, ge=0, le=20,
        doc="height of a crown's lowest leaves (over the simulated robot's top, 0.95 m, by "
        "the ground fit's error: docs/canopy.md)",
    )  # fmt: skip
    crown_top_m: float = param(3.5, gt=0, le=40, doc="height of a crown's top")
    lidar_sees_crowns: bool = param(
        True,
        doc="the crowns in the LiDAR's scene too (opaque spheroids); off: the sky's only, for "
        "the receiver (docs/canopy.md)",
    )
    elevation_mask_deg: float = param(15.0, ge=0, le=60, doc="the receiver tracks nothing lower")
    antenna_height_m: float = param(1.0, gt=0, le=10, doc="the simulated robot's antenna")
    fixed_below: float = param(
        0.10, ge=0, le=1, doc="RTK fixed while the crowns hide less than this share of the sky"
    )
    outage_above: float = param(
        0.70, ge=0, le=1, doc="dense canopy: outages while the crowns hide more than this share"
    )
    refix_s: float = param(4.0, ge=0, le=600, doc="float after the sky opens, before fixed")
    float_sigma_m: float = param(
        0.30, ge=0, le=10, doc="sigma of the float error where the crowns hide outage_above"
    )
    float_tau_s: float = param(8.0, gt=0, le=600, doc="time constant of the float error")
    reported_sigma_factor: float = param(
        0.4, gt=0, le=2, doc="the GST sigma over the true sigma (receivers understate)"
    )
    jump_rate_hz: float = param(
        0.03, ge=0, le=10, doc="multipath jumps per second where the crowns hide outage_above"
    )
    jump_m: tuple[float, float] = param((0.2, 1.0), ge=0, le=20, doc="size of a jump: [min, max]")
    jump_s: tuple[float, float] = param((0.2, 0.8), gt=0, le=60, doc="length of a jump: [min, max]")
    outage_rate_hz: float = param(0.02, ge=0, le=10, doc="outages per second in dense canopy")
    outage_s: tuple[float, float] = param(
        (10.0, 40.0), gt=0, le=3600, doc="length of an outage: [min, max]"
    )
    seed: int = param(0, ge=0, le=2**32 - 1, doc="the canopy receiver's random stream")

    def __post_init__(self) -> None:
        problems = []
        if not self.crown_base_m < self.crown_top_m:
            problems.append("crown_base_m: must be below crown_top_m")
        if not self.fixed_below <= self.outage_above:
            problems.append("fixed_below: must not exceed outage_above")
        for key in ("jump_m", "jump_s", "outage_s"):
            lo, hi = getattr(self, key)
            if lo > hi:
                problems.append(f"{key}: [min, max] with min <= max (got {[lo, hi]})")
        if problems:
            raise ValueError("\n".join(problems))


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str = param()
    planner: Any = param(
        "paper_sim", doc="the controller's planner: a set name or its parameters (resolved there)"
    )
    planner_set: str = param("inline")
    row: Row = param(default_factory=Row)
    start: tuple[float, float] = param((0.0, 0.0), ge=-MAX_ROW_LENGTH_M, le=MAX_ROW_LENGTH_M)
    goal: tuple[float, float] = param((20.0, 0.0), ge=-MAX_ROW_LENGTH_M, le=MAX_ROW_LENGTH_M)
    obstacles: tuple[ObstacleSpec, ...] = param(default_factory=tuple, max_items=MAX_OBSTACLES)
    paper: Mapping[str, PaperResult] = param(default_factory=dict, max_items=16)
    world: World = param(default_factory=World)
    canopy: CanopyParams | None = param(
        None, doc="crowns over the trunks for the simulated receiver (sim_hw/canopy.py)"
    )
    source: str = field(default="<scenario>", compare=False)

    def __post_init__(self) -> None:
        half = self.row.width_m / 2.0
        problems = []
        for key, p in (("start", self.start), ("goal", self.goal)):
            if abs(p[1]) >= half:
                problems.append(f"{key}: must lie inside the rows |d| < {half} (got {list(p)})")
        for i, ob in enumerate(self.obstacles):
            if ob.walk_mps and ob.kind != "person":
                problems.append(f"obstacles[{i}].walk_mps: only a person walks (kind: person)")
            if abs(ob.at[1]) + ob.radius_m >= half:
                problems.append(
                    f"obstacles[{i}].at: must lie inside the rows, |d| + radius_m < {half} "
                    f"(got {list(ob.at)}, radius {ob.radius_m})"
                )
            for key, p in (("start", self.start), ("goal", self.goal)):
                if math.dist(p, ob.at) <= ob.radius_m:
                    problems.append(
                        f"{key}: must not lie inside obstacles[{i}] at {list(ob.at)} "
                        f"radius {ob.radius_m} (got {list(p)})"
                    )
        if math.dist(self.start, self.goal) <= 0:
            problems.append(f"goal: must differ from start (got {list(self.goal)})")
        if problems:
            raise ValueError("\n".join(problems))


PlannerResolver = Callable[[Any, str], tuple[Any, str]]
"""``(spec, source) -> (planner, set name)``; raises ConfigError naming what is wrong."""


def scenario_from_mapping(
    data: Any, source: str = "<scenario>", resolve_planner: PlannerResolver | None = None
) -> Scenario:
    """Build and check a scenario; ``resolve_planner`` turns its ``planner`` entry into the
    controller's typed section (without one the entry stays as given: the world ignores it)."""
    if not isinstance(data, Mapping):
        raise ConfigError([f"{source}: must be a mapping (got {short(data)})"])
    data = dict(data)
    if resolve_planner is not None:
        data["planner"], data["planner_set"] = resolve_planner(
            data.get("planner", "paper_sim"), source
        )
    data.pop("source", None)
    sc = build(Scenario, data, source)
    object.__setattr__(sc, "source", source)
    problems = along_row_problems(sc)
    if problems:
        raise ConfigError([f"{source}: {line}" for line in problems])
    return sc


def along_row_problems(sc: Scenario) -> list[str]:
    """Start and goal lie along the row (0 <= s <= world.row_length_m)."""
    out = []
    length = sc.world.row_length_m
    for key in ("start", "goal"):
        s = getattr(sc, key)[0]
        if not 0.0 <= s <= length:
            out.append(
                f"{key}: must lie along the row, 0 <= s <= world.row_length_m = {length:g} "
                f"(got {list(getattr(sc, key))})"
            )
    return out


def load_scenario(path: str | Path, resolve_planner: PlannerResolver | None = None) -> Scenario:
    """Load and validate one scenario file; errors name the file, the key and the range."""
    return scenario_from_mapping(load_yaml(path), str(path), resolve_planner)


def paper_scenario_path(name: str) -> Path:
    return SCENARIO_DIR / f"{name}.yaml"

"""A campaign's orchards: orchard ``index`` of campaign ``seed``, drawn from its own random
stream (``numpy.random.default_rng([seed, index])``), so it is the same orchard whatever the
number of orchards, the workers or the machine that draws it.

An orchard is a small block (``mission/blockgen.py``): 1 or 2 lanes of 2.6 to 3.6 m, rows of
4 to 8 m at any bearing, each row up to 1 degree off the block's direction, trees every 1 to
3 m with some missing; up to two obstacles and sometimes a person standing beside a trunk
row, in the lanes' bands; a canopy of crowns over the trees (or open sky); and at most one
fault from the campaign's mix, at a drawn share of the run's planned time. The sizes keep a
run to well under a minute of wall time on this project's machines (docs/campaigns.md).

Nothing here runs anything: an :class:`Orchard` is plain data, its map GeoJSON from
:func:`orchard_geojson`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from mower_ctl.mission.blockgen import BlockSpec, block_geojson, row_lines_sd
from sim_hw.orchard import FAULT_KINDS

NO_FAULT = "none"
DEFAULT_FAULT_MIX = "none=6,lidar-blind=1,gnss-loss=1,rtk-float=1,person=1"  # canonical order
LANES = (1, 2)
LANE_WIDTH_M = (2.6, 3.6)
ROW_LENGTH_M = (4.0, 8.0)
ROW_LENGTH_JITTER_M = 0.5  # each row's length and start off the block's by up to this
ROW_ANGLE_DEG = 1.0  # each row this far off the block's direction at most
TREE_SPACING_M = (1.0, 3.0)
TRUNK_RADIUS_M = (0.05, 0.15)
MISSING_SHARE = (0.0, 0.15)  # each orchard's chance that a tree is missing
OBSTACLES = 2  # at most, each in a random lane
OBSTACLE_RADIUS_M = (0.05, 0.25)
OBSTACLE_HEIGHT_M = (0.3, 1.0)
END_MARGIN_M = 1.5  # obstacles and people this far inside the rows' ends
TRUNK_MARGIN_M = 0.6  # an obstacle's centre this far from a trunk line at least
PERSON_CHANCE = 0.25
PERSON_FROM_TRUNKS_M = (0.35, 0.6)  # a person stands this far inside a trunk line
PERSON_RADIUS_M = 0.25
PERSON_HEIGHT_M = 1.7
OPEN_SKY_CHANCE = 0.4
CROWN_RADIUS_M = (0.6, 1.6)  # the canopy's density: wider crowns hide more sky
FAULT_AT_SHARE = (0.1, 0.6)  # a fault starts at this share of the run's planned time
FAULT_LASTS_S = (2.0, 8.0)
PERSON_LASTS_S = (3.0, 10.0)


def parse_fault_mix(text: str) -> dict[str, float]:
    """``KIND=WEIGHT,...`` (KIND one of the simulator's fault kinds or ``none``; weights >= 0,
    at least one > 0) to a mapping in sim_hw's order of kinds; ValueError naming the part."""
    kinds = (NO_FAULT, *FAULT_KINDS)
    mix: dict[str, float] = {}
    for part in text.split(","):
        kind, eq, weight = part.strip().partition("=")
        if not eq or kind not in kinds:
            raise ValueError(
                f"--fault-mix {text!r}: {part.strip()!r} must be KIND=WEIGHT with KIND one of "
                f"{', '.join(kinds)}"
            )
        if kind in mix:
            raise ValueError(f"--fault-mix {text!r}: {kind} is given twice")
        try:
            w = float(weight)
        except ValueError:
            w = math.nan
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"--fault-mix {text!r}: the weight of {kind} must be a number >= 0")
        mix[kind] = w
    if not sum(mix.values()) > 0:
        raise ValueError(f"--fault-mix {text!r}: at least one weight must be > 0")
    return {k: mix[k] for k in kinds if k in mix}


def fault_mix_text(mix: Mapping[str, float]) -> str:
    """The canonical ``KIND=WEIGHT,...`` of a parsed mix (what a reproducing command gives)."""
    return ",".join(f"{k}={w:g}" for k, w in mix.items())


@dataclass(frozen=True, slots=True)
class Placed:
    """An obstacle or a person in the block frame (s along the rows, d to the left)."""

    kind: str  # "object" or "person"
    lane: int
    s_m: float
    d_m: float
    radius_m: float
    height_m: float
    shape: str = "cylinder"


@dataclass(frozen=True, slots=True)
class DrawnFault:
    """A fault of the mix: its kind, when it starts as a share of the planned time, how long."""

    kind: str
    at_share: float
    lasts_s: float


@dataclass(frozen=True, slots=True)
class Orchard:
    seed: int
    index: int
    spec: BlockSpec
    placed: tuple[Placed, ...]
    canopy: dict | None  # the scenario's canopy section (sim_hw/canopy.py), None: open sky
    fault: DrawnFault | None
    sim_seed: int  # the simulated sensors' noise

    def describe(self) -> dict:
        """What was drawn, JSON-able (for the report)."""
        s = self.spec
        return {
            "lanes": s.lanes,
            "lane_width_m": list(s.lane_width_m),
            "row_length_m": list(s.row_length_m),
            "bearing_deg": s.bearing_deg,
            "tree_spacing_m": s.tree_spacing_m,
            "trunk_radius_m": s.trunk_radius_m,
            "missing_trees": sum(len(v) for v in s.missing.values()),
            "obstacles": [asdict(p) for p in self.placed if p.kind == "object"],
            "people": [asdict(p) for p in self.placed if p.kind == "person"],
            "canopy_crown_radius_m": None if self.canopy is None else self.canopy["crown_radius_m"],
            "fault": None if self.fault is None else asdict(self.fault),
            "sim_seed": self.sim_seed,
        }


def _u(rng: np.random.Generator, bounds: tuple[float, float], digits: int = 2) -> float:
    return round(float(rng.uniform(*bounds)), digits)


def _jitter(rng: np.random.Generator, most: float) -> float:
    return float(rng.uniform(-most, most))


def _trunk_d_m(line_sd: np.ndarray, s_m: float) -> float:
    """The d of a row's trunk line at s (produced beyond its ends)."""
    (s0, d0), (s1, d1) = line_sd
    return float(d0 + (d1 - d0) * (s_m - s0) / (s1 - s0))


def draw_orchard(seed: int, index: int, mix: Mapping[str, float]) -> Orchard:
    """Orchard ``index`` of campaign ``seed`` (both >= 0) with faults drawn from ``mix``."""
    rng = np.random.default_rng([seed, index])
    lanes = int(rng.choice(LANES))
    rows = lanes + 1
    base_len = float(rng.uniform(*ROW_LENGTH_M))
    spacing = _u(rng, TREE_SPACING_M)
    lengths = [round(base_len + _jitter(rng, ROW_LENGTH_JITTER_M), 2) for _ in range(rows)]
    missing_share = float(rng.uniform(*MISSING_SHARE))
    missing: dict[int, list[int]] = {}
    for r in range(rows):
        trees = int(math.floor(lengths[r] / spacing)) + 1
        gone = [k for k in range(trees) if rng.random() < missing_share]
        if gone:
            missing[r] = gone
    spec = BlockSpec(
        lanes=lanes,
        lane_width_m=tuple(_u(rng, LANE_WIDTH_M) for _ in range(lanes)),
        row_length_m=tuple(lengths),
        row_start_m=tuple(round(_jitter(rng, ROW_LENGTH_JITTER_M), 2) for _ in range(rows)),
        row_angle_deg=tuple(round(_jitter(rng, ROW_ANGLE_DEG), 2) for _ in range(rows)),
        bearing_deg=_u(rng, (0.0, 360.0)),
        tree_spacing_m=spacing,
        trunk_radius_m=_u(rng, TRUNK_RADIUS_M, 3),
        missing=missing,
    )
    placed = _place(rng, spec)
    canopy = None
    if rng.random() >= OPEN_SKY_CHANCE:
        canopy = {
            "crown_radius_m": _u(rng, CROWN_RADIUS_M),
            "seed": int(rng.integers(0, 2**32 - 1)),
        }
    kinds = list(mix)
    weights = np.array([mix[k] for k in kinds], float)
    kind = str(rng.choice(kinds, p=weights / weights.sum()))
    fault = None
    if kind != NO_FAULT:
        lasts = PERSON_LASTS_S if kind == "person" else FAULT_LASTS_S
        fault = DrawnFault(kind, _u(rng, FAULT_AT_SHARE, 3), _u(rng, lasts, 1))
    return Orchard(seed, index, spec, placed, canopy, fault, int(rng.integers(0, 2**31 - 1)))


def _place(rng: np.random.Generator, spec: BlockSpec) -> tuple[Placed, ...]:
    """Obstacles in the lanes' bands (TRUNK_MARGIN_M from the trunk lines), and perhaps a
    person beside a trunk line, all END_MARGIN_M inside the rows' ends."""
    lines = row_lines_sd(spec)
    s_lo = max(float(line[0, 0]) for line in lines) + END_MARGIN_M
    s_hi = min(float(line[1, 0]) for line in lines) - END_MARGIN_M
    out = []
    for _ in range(int(rng.integers(0, OBSTACLES + 1))):
        lane = int(rng.integers(0, spec.lanes))
        s = float(rng.uniform(s_lo, s_hi))
        lo = _trunk_d_m(lines[lane], s) + TRUNK_MARGIN_M
        hi = _trunk_d_m(lines[lane + 1], s) - TRUNK_MARGIN_M
        out.append(
            Placed(
                "object",
                lane,
                round(s, 3),
                round(float(rng.uniform(lo, hi)), 3),
                _u(rng, OBSTACLE_RADIUS_M, 3),
                _u(rng, OBSTACLE_HEIGHT_M),
                "box" if rng.random() < 0.5 else "cylinder",
            )
        )
    if rng.random() < PERSON_CHANCE:
        lane = int(rng.integers(0, spec.lanes))
        s = float(rng.uniform(s_lo, s_hi))
        inside = float(rng.uniform(*PERSON_FROM_TRUNKS_M))
        if rng.random() < 0.5:
            d = _trunk_d_m(lines[lane], s) + inside
        else:
            d = _trunk_d_m(lines[lane + 1], s) - inside
        out.append(
            Placed("person", lane, round(s, 3), round(d, 3), PERSON_RADIUS_M, PERSON_HEIGHT_M)
        )
    return tuple(out)


def orchard_geojson(o: Orchard) -> dict:
    """The orchard's map, as a grower would draw it (docs/missions.md)."""
    return block_geojson(o.spec)

"""The mission plan: passes per lane, their order across the block, the headland turns.

Passes per lane (``mission.cut_width_m``, ``overlap_m``, ``trunk_clearance_m``,
``edge_overlap_m``): the mowable band of a lane runs from ``trunk_clearance_m`` inside one trunk
line to as much inside the other, and the outer passes cut ``edge_overlap_m`` past it (the
robot's lateral error must not leave a sliver along the edge); n passes cover it where it is
widest, n = 1 + ceil((W - cut) / (cut - overlap)), and pass k runs at the fraction k / (n - 1)
across the band at each end of the lane, so rows a few degrees off parallel get passes that
follow them (the spacing never exceeds cut - overlap, the outer passes' cut reaches the band's
edges).

The order: every pass of the block is a track, driven alternately away from the near headland (s
= 0 of its lane) and back towards it. Boustrophedon drives them in order across the block; the
plan searches an order that shortens the non-working distance (Bochtis and Vougioukas 2008:
skipping passes so that consecutive ones are two turning radii apart turns an omega into a
U-turn): a greedy order, then swaps and reversals of the order while they shorten the estimated
sum of turns (Dubins lengths). The chosen order's turns are then planned and checked against the
map (:mod:`mower_ctl.mission.turns`).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from mower_base.params import ConfigError
from mower_ctl.config.control import MissionConfig
from mower_ctl.geo import RowFrame
from mower_ctl.mission.dubins import dubins_paths
from mower_ctl.mission.geomap import OrchardMap
from mower_ctl.mission.lanes import Lane, derive_lanes
from mower_ctl.mission.turns import (
    NoTurn,
    Turn,
    TurnSpace,
    candidate_turns,
    effective_radius_m,
    plan_turn,
)

EXIT_ESTIMATE_M = 0.6  # the exit the order's estimate assumes (the plan finds the real one)
EXACT_WITHIN = 8  # tracks this close in the order across the block: their turns planned


@dataclass(frozen=True, slots=True)
class PlannedPass:
    lane: Lane
    index: int  # across its lane, 0 = at the right trunk line
    track: int  # across the block, 0 = the rightmost pass of the block
    forward: bool  # along the lane's +s
    frame: RowFrame  # this pass's row frame: +s the driving direction
    start_sd: tuple[float, float]  # in ``frame``
    end_sd: tuple[float, float]

    @property
    def length_m(self) -> float:
        return math.dist(self.start_sd, self.end_sd)

    @property
    def drive_frame(self) -> RowFrame:
        """The frame the lane's planner drives this pass in: centred on the pass line (the
        paper's row field pulls the robot to the centre line of its lane), +s along it."""
        x0, y0, yaw = self.start_pose()
        return RowFrame((x0, y0), math.degrees(math.pi / 2.0 - yaw) % 360.0)

    @property
    def drive_width_m(self) -> float:
        """The planner's lane for this pass: twice the distance from the pass line to the
        nearer trunk line (its near row is the real one, its far row the mirror image)."""
        lane = self.lane
        ends = lane.frame.to_row_array(np.array([self.start_pose()[:2], self.end_pose()[:2]]))
        near = min(min(d - lane.d_at("right", s), lane.d_at("left", s) - d) for s, d in ends)
        return 2.0 * near

    @property
    def lane_in_drive_frame(self) -> tuple[float, float]:
        """The lane about this pass in its drive frame: (width, d of its centre line) of the
        band between the trunks' faces (the trunk lines less their trunks' radii) that holds
        at both ends of the pass (rows that are not parallel make it narrower than the lane).
        The planner keeps the robot's centre as far from its edges as the corridor's from
        the trunk lines; with improved-plus's row margin a trunk passed at that edge stays
        out of the stop zone's band."""
        lane, drive = self.lane, self.drive_frame
        lo, hi = -math.inf, math.inf
        for x, y, _ in (self.start_pose(), self.end_pose()):
            s, _ = lane.frame.to_row(x, y)
            faces = []
            for side, row in (("right", lane.right), ("left", lane.left)):
                d = drive.to_row(*lane.frame.to_enu(s, lane.d_at(side, s)))[1]
                faces.append((d, row.trunk_radius_m))
            (d0, r0), (d1, r1) = sorted(faces)
            lo, hi = max(lo, d0 + r0), min(hi, d1 - r1)
        return hi - lo, (hi + lo) / 2.0

    def start_pose(self) -> tuple[float, float, float]:
        return self._pose(self.start_sd)

    def end_pose(self) -> tuple[float, float, float]:
        return self._pose(self.end_sd)

    def _pose(self, sd: tuple[float, float]) -> tuple[float, float, float]:
        x, y = self.frame.to_enu(*sd)
        (x0, y0), (x1, y1) = self.frame.to_enu(*self.start_sd), self.frame.to_enu(*self.end_sd)
        return x, y, math.atan2(y1 - y0, x1 - x0)


@dataclass(frozen=True, slots=True)
class Track:
    """One pass line of a lane, both ways."""

    lane: Lane
    index: int
    near_d_m: float  # lane frame, at s = 0
    far_d_m: float  # at s = length

    def driven(self, track: int, forward: bool, overrun_m: float = 0.0) -> PlannedPass:
        """This line as a pass, ``overrun_m`` beyond both ends of its lane."""
        L, f, o = self.lane.length_m, self.lane.frame, overrun_m
        slope = (self.far_d_m - self.near_d_m) / L
        d0, d1 = self.near_d_m - slope * o, self.far_d_m + slope * o
        if forward:
            return PlannedPass(self.lane, self.index, track, True, f, (-o, d0), (L + o, d1))
        back = f.reversed_at(L)
        return PlannedPass(self.lane, self.index, track, False, back, (-o, -d1), (L + o, -d0))


def lane_tracks(lane: Lane, m: MissionConfig) -> list[Track]:
    c, cut, step = (
        m.trunk_clearance_m - m.edge_overlap_m,
        m.cut_width_m,
        m.cut_width_m - m.overlap_m,
    )
    lo = [lane.d_right_m[k] + c + cut / 2.0 for k in (0, 1)]
    hi = [lane.d_left_m[k] - c - cut / 2.0 for k in (0, 1)]
    span = max(hi[0] - lo[0], hi[1] - lo[1])
    if min(hi[0] - lo[0], hi[1] - lo[1]) < 0:
        raise ConfigError(
            [
                f"lane {lane.id}: {lane.width_m:.2f} m wide, too narrow for one pass of "
                f"mission.cut_width_m = {cut:g} with mission.trunk_clearance_m = "
                f"{m.trunk_clearance_m:g} each side"
            ]
        )
    n = 1 + max(0, math.ceil(span / step - 1e-9))
    out = []
    for k in range(n):
        f = k / (n - 1) if n > 1 else 0.5
        out.append(Track(lane, k, lo[0] + f * (hi[0] - lo[0]), lo[1] + f * (hi[1] - lo[1])))
    return out


@dataclass(frozen=True, slots=True)
class Sequence:
    passes: tuple[PlannedPass, ...]
    turns: tuple[Turn, ...]
    unfit_turns: int = 0  # turns that do not fit the map (the baseline only)

    @property
    def working_m(self) -> float:
        return sum(p.length_m for p in self.passes)

    @property
    def non_working_m(self) -> float:
        return sum(t.length_m for t in self.turns)


@dataclass(frozen=True, slots=True)
class MissionPlan:
    map: OrchardMap
    lanes: tuple[Lane, ...]
    plan: Sequence
    boustrophedon: Sequence
    radius_m: float
    digest: str  # of the map and the plan's parameters
    order_bound_m: float  # no order of these turns sums to less (order_lower_bound_m)
    space: TurnSpace  # where its turns may go (a touch-up's too)

    @property
    def passes(self) -> tuple[PlannedPass, ...]:
        return self.plan.passes

    @property
    def turns(self) -> tuple[Turn, ...]:
        return self.plan.turns


def _estimate(
    a: tuple[float, float, float], b: tuple[float, float, float], r: float, pivot: bool
) -> float:
    e = EXIT_ESTIMATE_M
    pa = (a[0] + e * math.cos(a[2]), a[1] + e * math.sin(a[2]), a[2])
    pb = (b[0] - e * math.cos(b[2]), b[1] - e * math.sin(b[2]), b[2])
    best = dubins_paths(pa, pb, r)[0].length_m
    gap = math.hypot(pb[0] - pa[0], pb[1] - pa[1])
    if pivot and gap < 2 * r:
        best = min(best, gap)
    return best + 2 * e


def _cost_tables(
    tracks: list[Track], r: float, pivot: bool, overrun_m: float, space: TurnSpace
) -> tuple[np.ndarray, np.ndarray]:
    """far[i, j]: from track i driven forward to track j driven back (turning at s = length);
    near[i, j]: from i driven back to j driven forward (turning at s = 0). Between tracks
    within ``EXACT_WITHIN`` of one another across the block the turn is planned and checked
    (its real length, inf where none fits); farther apart, the Dubins estimate."""
    n = len(tracks)
    fwd = [t.driven(0, True, overrun_m) for t in tracks]
    back = [t.driven(0, False, overrun_m) for t in tracks]
    far = np.full((n, n), np.inf)
    near = np.full((n, n), np.inf)

    def cost(a: PlannedPass, b: PlannedPass, exact: bool) -> float:
        ea, sb = a.end_pose(), b.start_pose()
        if not exact:
            return _estimate(ea, sb, r, pivot)
        try:
            return plan_turn(ea, sb, space, r, pivot).length_m
        except NoTurn:
            return math.inf

    for i in range(n):
        for j in range(n):
            if i != j:
                exact = abs(i - j) <= EXACT_WITHIN
                far[i, j] = cost(fwd[i], back[j], exact)
                near[i, j] = cost(back[i], fwd[j], exact)
    return far, near


def _order_cost(order: list[int], far: np.ndarray, near: np.ndarray) -> float:
    return float(
        sum((far if p % 2 == 0 else near)[order[p], order[p + 1]] for p in range(len(order) - 1))
    )


def _greedy(first: int, far: np.ndarray, near: np.ndarray) -> list[int]:
    n = len(far)
    order, left = [first], set(range(n)) - {first}
    while left:
        table = far if len(order) % 2 == 1 else near
        i = order[-1]
        j = min(left, key=lambda k: (table[i, k], k))
        order.append(j)
        left.remove(j)
    return order


def _improve(order: list[int], far: np.ndarray, near: np.ndarray) -> list[int]:
    """Swaps of two positions and reversals of a stretch, while either shortens the sum."""
    best = _order_cost(order, far, near)
    n = len(order)
    improved = True
    rounds = 0
    while improved and rounds < 50:
        improved, rounds = False, rounds + 1
        for p in range(n):
            for q in range(p + 1, n):
                for move in ("swap", "reverse"):
                    cand = order[:]
                    if move == "swap":
                        cand[p], cand[q] = cand[q], cand[p]
                    else:
                        cand[p : q + 1] = cand[p : q + 1][::-1]
                    c = _order_cost(cand, far, near)
                    if c < best - 1e-9:
                        order, best, improved = cand, c, True
    return order


class _Unfit(Exception):
    def __init__(self, position: int, message: str):
        super().__init__(message)
        self.position = position


def _sequence(
    order: list[int],
    tracks: list[Track],
    space: TurnSpace,
    r: float,
    pivot: bool,
    what: str,
    overrun_m: float,
    strict: bool = True,
) -> Sequence:
    """The passes in ``order`` and the turns between them. A turn that does not fit raises
    _Unfit (``strict``), or (the boustrophedon baseline) is its shortest word unchecked,
    counted in ``unfit_turns``."""
    passes = tuple(tracks[k].driven(p, p % 2 == 0, overrun_m) for p, k in enumerate(order))
    turns = []
    unfit = 0
    for p, (a, b) in enumerate(zip(passes, passes[1:], strict=False)):
        # the headland's depth: beyond the farther of the two pass ends, outwards
        ea, sb = a.end_pose(), b.start_pose()
        ux, uy = math.cos(ea[2]), math.sin(ea[2])
        reach = max(0.0, (sb[0] - ea[0]) * ux + (sb[1] - ea[1]) * uy)
        axis = ((ea[0] + reach * ux, ea[1] + reach * uy), (ux, uy))
        try:
            turns.append(plan_turn(ea, sb, space, r, pivot, axis))
        except NoTurn as exc:
            if not strict:
                turns.append(candidate_turns(ea, sb, EXIT_ESTIMATE_M, r, pivot)[0])
                unfit += 1
                continue
            raise _Unfit(
                p,
                f"{what}: from lane {a.lane.id} pass {a.index} to lane {b.lane.id} pass "
                f"{b.index}: {exc}; widen the headland or the boundary",
            ) from None
    return Sequence(passes, tuple(turns), unfit)


MAX_REPLANS = 12  # orders tried after a turn of the chosen one did not fit


def _best_order(far: np.ndarray, near: np.ndarray) -> list[int]:
    n = len(far)
    ident = list(range(n))
    candidates = [_improve(_greedy(first, far, near), far, near) for first in {0, n - 1}]
    candidates.append(_improve(ident, far, near))
    return min(candidates, key=lambda o: (_order_cost(o, far, near), o))


# the mission parameters a plan is made from (plan_mission reads these and ``outline``)
DIGEST_KEYS = (
    "cut_width_m",
    "overlap_m",
    "trunk_clearance_m",
    "edge_overlap_m",
    "turn_radius_m",
    "turn_speed_mps",
    "inner_wheel_min_mps",
    "allow_pivot",
    "turn_clearance_m",
    "pass_overrun_m",
)


def plan_digest(m: OrchardMap, cfg: MissionConfig, track_width_m: float) -> str:
    text = json.dumps(
        {k: getattr(cfg, k) for k in DIGEST_KEYS}
        | {
            "map": m.digest,
            "track_width_m": track_width_m,
            "outline": [cfg.outline.front_m, cfg.outline.rear_m, cfg.outline.half_width_m],
        },
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def plan_mission(m: OrchardMap, cfg: MissionConfig, track_width_m: float) -> MissionPlan:
    """The block's plan and, beside it, plain boustrophedon on the same passes and turns."""
    lanes = derive_lanes(m)
    tracks = [t for lane in lanes for t in lane_tracks(lane, cfg)]
    r = effective_radius_m(cfg, track_width_m)
    space = TurnSpace(m, cfg, [lane.polygon() for lane in lanes])
    far, near = _cost_tables(tracks, r, cfg.allow_pivot, cfg.pass_overrun_m, space)
    ident = list(range(len(tracks)))
    bous = _sequence(
        ident, tracks, space, r, cfg.allow_pivot, m.source, cfg.pass_overrun_m, strict=False
    )
    for _ in range(MAX_REPLANS):
        order = _best_order(far, near)
        try:
            plan = _sequence(order, tracks, space, r, cfg.allow_pivot, m.source, cfg.pass_overrun_m)
            break
        except _Unfit as exc:  # that turn is out: order again without it
            failure = exc
            table = far if exc.position % 2 == 0 else near
            table[order[exc.position], order[exc.position + 1]] = math.inf
    else:
        raise ConfigError([str(failure)])
    if not bous.unfit_turns and bous.non_working_m < plan.non_working_m:  # misjudged
        plan = bous
    bound = order_lower_bound_m(far, near)
    digest = plan_digest(m, cfg, track_width_m)
    return MissionPlan(m, lanes, plan, bous, r, digest, bound, space)


def order_lower_bound_m(far: np.ndarray, near: np.ndarray) -> float:
    """A lower bound on the non-working distance of any order of the passes with these
    turns: every pass but the last is left by one turn and every pass but the first is
    entered by one, so the turns of an order are an assignment of successors (the
    Hungarian method over the shorter of each pair's two turns, a dummy pass closing the
    path). It allows loops and ignores at which headland a turn lies: the best order over
    these tables (planned turns within EXACT_WITHIN tracks, estimates beyond) is at least
    this long."""
    from scipy.optimize import linear_sum_assignment

    n = len(far)
    if n < 2:
        return 0.0
    both = np.minimum(far, near)
    big = 1e6  # a turn that does not fit
    cost = np.zeros((n + 1, n + 1))
    cost[:n, :n] = np.where(np.isfinite(both), both, big)
    np.fill_diagonal(cost[:n, :n], big)
    cost[n, n] = big  # the dummy closes the path once: one pass starts, one ends
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum())


def lane_order(plan: MissionPlan) -> list[Lane]:
    """The lanes in the order the plan first enters them."""
    out: list[Lane] = []
    for p in plan.passes:
        if p.lane not in out:
            out.append(p.lane)
    return out


def plan_summary(plan: MissionPlan) -> dict:
    """The plan as JSON (``mower-ctl mission plan --json``)."""
    per_lane: dict[str, int] = {}
    for p in plan.passes:
        per_lane[p.lane.id] = per_lane.get(p.lane.id, 0) + 1
    bn = plan.boustrophedon.non_working_m
    return {
        "map": plan.map.source,
        "datum": {
            "lat_deg": plan.map.datum[0],
            "lon_deg": plan.map.datum[1],
            "h_m": plan.map.datum[2],
            "from": plan.map.datum_from,
        },
        "digest": plan.digest,
        "turn_radius_m": round(plan.radius_m, 3),
        "lanes": [
            {
                "id": lane.id,
                "passes": per_lane[lane.id],
                "length_m": round(lane.length_m, 3),
                "width_m": round(lane.width_m, 3),
                "bearing_deg": round(lane.frame.bearing_deg, 3),
            }
            for lane in lane_order(plan)
        ],
        "passes": [
            {
                "lane": p.lane.id,
                "index": p.index,
                "direction": "forward" if p.forward else "back",
                "length_m": round(p.length_m, 3),
                "start_enu_m": [round(v, 3) for v in p.start_pose()[:2]],
                "end_enu_m": [round(v, 3) for v in p.end_pose()[:2]],
            }
            for p in plan.passes
        ],
        "turns": [
            {
                "type": t.type,
                "length_m": round(t.length_m, 3),
                "word": t.word,
                "exit_m": round(t.exit_m, 3),
                "headland_depth_m": round(t.headland_depth_m, 3),
            }
            for t in plan.turns
        ],
        "working_m": round(plan.plan.working_m, 3),
        "non_working_m": round(plan.plan.non_working_m, 3),
        "boustrophedon_non_working_m": round(bn, 3),
        "boustrophedon_unfit_turns": plan.boustrophedon.unfit_turns,
        "non_working_saving_fraction": round(1.0 - plan.plan.non_working_m / bn, 4) if bn else 0.0,
        "non_working_bound_m": round(plan.order_bound_m, 3),
        "headland_depth_m": round(max((t.headland_depth_m for t in plan.turns), default=0.0), 3),
    }

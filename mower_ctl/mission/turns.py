"""Headland turns for a skid-steer between the end of one pass and the start of the next.

A turn is a straight exit of ``e`` metres beyond the pass's end, a Dubins path of the effective
turning radius (forward only), and a straight entry of ``e`` metres (at least ``ENTRY_MIN_M``)
into the next pass: the entry leaves the robot aligned with the pass before the lane's planner
takes over. Its type: ``u-turn`` (arcs turning through about half a circle, the next pass at
least two radii away), ``omega`` (a bulb: more turning, the next pass closer than two radii) or
``pivot`` (turns in place; only with ``mission.allow_pivot``, and only where the next pass is
closer than two radii).

The effective radius keeps the inner wheel at ``inner_wheel_min_mps`` or more forward at
``turn_speed_mps``: v_inner = v (1 - b / 2R) for a track b, so R >= (b / 2) / (1 - v_min / v).
No planned turn but a pivot makes a wheel reverse.

A turn is accepted only when the robot's outline, at every sampled pose, stays inside the
boundary and the turning space (the rows' hull and the headland), and keeps ``turn_clearance_m``
from every trunk and keep-out; the exit grows by ``EXIT_STEP_M`` until one word fits, up to the
headland's depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely import Polygon
from shapely.ops import unary_union

from mower_ctl.config.control import MissionConfig
from mower_ctl.mission.dubins import dubins_paths
from mower_ctl.mission.geomap import OrchardMap

SAMPLE_M = 0.1  # poses along a turn are checked this often
PIVOT_STEP_RAD = math.radians(10.0)
EXIT_STEP_M = 0.2
ENTRY_MIN_M = 0.3  # the straight entry at least: the hand-over (0.2 m before its end) lies on it
MAX_EXIT_M = 20.0
UTURN_MAX_TURNING_RAD = math.pi + math.radians(30.0)
OUTLINE_POINT_STEP_M = 0.15  # the outline is checked at points this far apart


def effective_radius_m(m: MissionConfig, track_width_m: float) -> float:
    """The smallest radius the planner uses: the configured one, or larger so the inner
    wheel keeps ``inner_wheel_min_mps`` forward at ``turn_speed_mps``."""
    need = (track_width_m / 2.0) / (1.0 - m.inner_wheel_min_mps / m.turn_speed_mps)
    return max(m.turn_radius_m, need)


@dataclass(frozen=True, slots=True)
class Turn:
    type: str  # "u-turn", "omega", "pivot"
    poses: np.ndarray  # (N, 4): x_m, y_m, yaw_rad, curvature (1/m; nan = turning in place)
    length_m: float  # distance the centre travels (a pivot's rotations add none)
    exit_m: float
    word: str  # the Dubins word, or "pivot"
    headland_depth_m: float = 0.0  # how far beyond the farther pass end it reaches

    def inner_wheel_min_mps(self, speed_mps: float, track_width_m: float) -> float:
        """The slowest inner wheel over the turn at ``speed_mps`` (negative: it reverses;
        a pivot turns with the wheels at -+speed)."""
        k = self.poses[:, 3]
        if np.isnan(k).any():
            return -speed_mps
        return float(speed_mps * (1.0 - np.abs(k).max() * track_width_m / 2.0))


REPEATED_POINT_M = 1e-9  # vertices closer than this are one


def mitre_offset(polygon: Polygon, distance_m: float) -> Polygon:
    """``polygon`` grown by ``distance_m`` (shrunk when negative) with mitred corners.

    Two vertices a rounding error apart (GEOS's convex hull of lanes and rows gave two 3e-17 m
    apart in campaign seed 1's orchard 2) make a segment with no direction: GEOS then bevels
    that corner instead of mitring it (4.7 m2 of turning room lost there) and numpy warns
    of an invalid value. Such repeats go first."""
    clean = shapely.remove_repeated_points(polygon, REPEATED_POINT_M)
    return clean.buffer(distance_m, join_style="mitre")


class TurnSpace:
    """Where a turn may take the robot: the boundary, the turning space, no trunk, no
    keep-out, each with the clearance."""

    def __init__(self, m: OrchardMap, cfg: MissionConfig, lane_polygons: list[Polygon]):
        c = cfg.turn_clearance_m
        hull = unary_union([*lane_polygons, *[shapely.LineString(r.line_enu_m) for r in m.rows]])
        hull = hull.convex_hull
        if m.headlands:
            room = unary_union([hull, *[h.polygon for h in m.headlands]])
        elif m.headland_width_m is not None:
            room = mitre_offset(hull, m.headland_width_m)
        else:
            room = m.boundary.polygon
        self.room = room.intersection(mitre_offset(m.boundary.polygon, -c))
        shapely.prepare(self.room)
        self.keepout = (
            unary_union([k.polygon.buffer(c) for k in m.keepouts]) if m.keepouts else None
        )
        if self.keepout is not None:
            shapely.prepare(self.keepout)
        trees = [r.trees_enu_m for r in m.rows]
        radii = [np.full(len(t), r.trunk_radius_m) for t, r in zip(trees, m.rows, strict=True)]
        self.trunks = np.vstack(trees)
        self.trunk_reach_m = np.concatenate(radii) + c
        o = cfg.outline
        self.front_m, self.rear_m, self.half_m = o.front_m, o.rear_m, o.half_width_m
        self._outline = _outline_points(o.front_m, o.rear_m, o.half_width_m)

    def outline_enu(self, poses: np.ndarray) -> np.ndarray:
        """(P * K, 2) the outline's points at every pose."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        px, py = self._outline[:, 0], self._outline[:, 1]
        x = poses[:, 0:1] + c[:, None] * px - s[:, None] * py
        y = poses[:, 1:2] + s[:, None] * px + c[:, None] * py
        return np.column_stack([x.ravel(), y.ravel()])

    def trunk_gap_m(self, poses: np.ndarray) -> float:
        """The smallest distance from the outline at the poses to a trunk's surface."""
        lo = poses[:, :2].min(axis=0) - 3.0
        hi = poses[:, :2].max(axis=0) + 3.0
        near = np.all((self.trunks >= lo) & (self.trunks <= hi), axis=1)
        if not near.any():
            return math.inf
        t, reach = self.trunks[near], self.trunk_reach_m[near] - 0.0
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        dx, dy = t[None, :, 0] - poses[:, 0:1], t[None, :, 1] - poses[:, 1:2]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ex = np.maximum(np.maximum(lx - self.front_m, -self.rear_m - lx), 0.0)
        ey = np.maximum(np.abs(ly) - self.half_m, 0.0)
        return float((np.hypot(ex, ey) - (reach[None, :])).min())

    def fits(self, poses: np.ndarray) -> bool:
        pts = self.outline_enu(poses)
        if not shapely.contains_xy(self.room, pts[:, 0], pts[:, 1]).all():
            return False
        if (
            self.keepout is not None
            and shapely.intersects_xy(self.keepout, pts[:, 0], pts[:, 1]).any()
        ):
            return False
        return self.trunk_gap_m(poses) >= 0.0


def _outline_points(front: float, rear: float, half: float) -> np.ndarray:
    nx = max(2, math.ceil((front + rear) / OUTLINE_POINT_STEP_M) + 1)
    ny = max(2, math.ceil(2 * half / OUTLINE_POINT_STEP_M) + 1)
    xs, ys = np.linspace(-rear, front, nx), np.linspace(-half, half, ny)
    edge = [(x, -half) for x in xs] + [(x, half) for x in xs]
    edge += [(-rear, y) for y in ys] + [(front, y) for y in ys]
    return np.array(edge, float)


def _straight(x: float, y: float, yaw: float, length: float) -> np.ndarray:
    n = max(1, math.ceil(length / SAMPLE_M))
    t = np.linspace(0.0, length, n + 1)
    return np.column_stack(
        [x + t * math.cos(yaw), y + t * math.sin(yaw), np.full(n + 1, yaw), np.zeros(n + 1)]
    )


def _pivot(x: float, y: float, yaw0: float, yaw1: float) -> np.ndarray:
    delta = math.remainder(yaw1 - yaw0, 2 * math.pi)
    n = max(1, math.ceil(abs(delta) / PIVOT_STEP_RAD))
    yaws = yaw0 + delta * np.linspace(0.0, 1.0, n + 1)
    return np.column_stack([np.full(n + 1, x), np.full(n + 1, y), yaws, np.full(n + 1, np.nan)])


def candidate_turns(
    end: tuple[float, float, float],
    start: tuple[float, float, float],
    exit_m: float,
    radius_m: float,
    allow_pivot: bool,
) -> list[Turn]:
    """The turns with an exit and entry of ``exit_m``, shortest first (not yet checked)."""
    entry_m = max(exit_m, ENTRY_MIN_M)
    a = (end[0] + exit_m * math.cos(end[2]), end[1] + exit_m * math.sin(end[2]), end[2])
    b = (start[0] - entry_m * math.cos(start[2]), start[1] - entry_m * math.sin(start[2]), start[2])
    out_leg = _straight(end[0], end[1], end[2], exit_m)
    in_leg = _straight(b[0], b[1], b[2], entry_m)
    gap = math.hypot(b[0] - a[0], b[1] - a[1])
    turns = []
    if allow_pivot and gap < 2.0 * radius_m:
        heading = math.atan2(b[1] - a[1], b[0] - a[0]) if gap > 1e-9 else a[2]
        across = _straight(a[0], a[1], heading, gap)
        body = np.vstack(
            [_pivot(*a[:2], a[2], heading), across[1:], _pivot(*b[:2], heading, b[2])[1:]]
        )
        poses = np.vstack([out_leg, body[1:], in_leg[1:]])
        turns.append(Turn("pivot", poses, gap + exit_m + entry_m, exit_m, "pivot"))
    for p in dubins_paths(a, b, radius_m):
        kind = "u-turn" if p.is_csc and p.turning_rad <= UTURN_MAX_TURNING_RAD else "omega"
        body = p.sample(SAMPLE_M)
        body[-1, 3] = 0.0  # and the entry's straight starts at its end
        poses = np.vstack([out_leg[:-1], body, in_leg[1:]])  # the exit's end starts the body
        turns.append(Turn(kind, poses, p.length_m + exit_m + entry_m, exit_m, p.word))
    return sorted(turns, key=lambda t: t.length_m)


class NoTurn(ValueError):
    """No turn fits between two passes."""


def plan_turn(
    end: tuple[float, float, float],
    start: tuple[float, float, float],
    space: TurnSpace,
    radius_m: float,
    allow_pivot: bool,
    depth_axis: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> Turn:
    """The shortest turn that fits, growing the exit until one does. ``depth_axis`` (a point
    on the row-end line and the outward unit vector) measures the headland depth used."""
    e = 0.0
    while e <= MAX_EXIT_M:
        if e > 0 and not space.fits(_straight(end[0], end[1], end[2], e)):
            break  # the exit itself leaves the room: a longer one cannot help
        for t in candidate_turns(end, start, e, radius_m, allow_pivot):
            if space.fits(t.poses):
                depth = 0.0
                if depth_axis is not None:
                    (ox, oy), (ux, uy) = depth_axis
                    depth = float(((t.poses[:, 0] - ox) * ux + (t.poses[:, 1] - oy) * uy).max())
                    depth += space.front_m
                return Turn(t.type, t.poses, t.length_m, t.exit_m, t.word, max(depth, 0.0))
        e += EXIT_STEP_M
    raise NoTurn(f"no turn fits (exits up to {min(e, MAX_EXIT_M):.1f} m tried)")

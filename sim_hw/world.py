"""The simulated orchard: ground, tree trunks and obstacles, and vectorized ray casting.

Built from a scenario (``mower_ctl.config.scenario.Scenario``): the lane's row frame (s along
the row, d lateral, positive to the left) is placed in the local ENU frame by
``world.row_origin_enu_m`` and ``world.row_bearing_deg`` (the +s direction, clockwise from
north). Trunks are vertical cylinders every ``tree_spacing_m`` along s in [0, row_length_m] at
d = +-L/2 (less the lane's missing trees, ``missing_left``/``missing_right``); obstacles are
cylinders or boxes (a square of side 2 r, aligned with the row) of their height standing on
the ground; the ground is a plane rising ``ground_slope_deg`` along +s.

Ray casting is vectorized: the ground for every ray at once, and each solid only for the groups
of rays (a firing block's 32) whose horizontal bearings overlap the solid's angular extent seen
from the sensor (one vectorized solids x groups test), so the 5760 rays of a 20 ms simulation
step against dozens of trunks cost a fraction of a millisecond.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

log = logging.getLogger(__name__)

KIND_NONE = 0
KIND_GROUND = 1
KIND_TRUNK = 2
KIND_OBSTACLE = 3
KIND_PERSON = 4  # an obstacle to the LiDAR; the truth keeps its clearance apart
KIND_CROWN = 5  # a tree's crown over the lane: the LiDAR sees it, the robot passes under it

SHAPE_CYLINDER, SHAPE_BOX, SHAPE_SPHEROID = 0, 1, 2  # the solid columns' shape code


@dataclass(frozen=True, slots=True)
class Solid:
    """A vertical cylinder, a row-aligned box of half side ``radius_m`` (``box``), or a
    spheroid of horizontal radius ``radius_m`` between the heights ``z0_m`` and ``z1_m``
    (``spheroid``: a crown)."""

    x_m: float  # centre, ENU
    y_m: float
    radius_m: float
    z0_m: float  # bottom (ground height at the centre)
    z1_m: float  # top
    kind: int
    box: bool = False
    s_m: float = math.nan  # centre in the row frame (for tests and reports)
    d_m: float = math.nan
    spheroid: bool = False

    @property
    def shape(self) -> int:
        return SHAPE_SPHEROID if self.spheroid else SHAPE_BOX if self.box else SHAPE_CYLINDER


@dataclass(frozen=True, slots=True)
class RowFrame:
    """Row frame <-> ENU: origin, +s unit vector and +d (left) unit vector in ENU."""

    origin_x_m: float
    origin_y_m: float
    bearing_deg: float  # +s direction, clockwise from north
    width_m: float  # L: rows at d = +-L/2

    @property
    def us(self) -> tuple[float, float]:
        b = math.radians(self.bearing_deg)
        return math.sin(b), math.cos(b)

    @property
    def ud(self) -> tuple[float, float]:
        sx, sy = self.us
        return -sy, sx

    @property
    def yaw_rad(self) -> float:
        """Yaw (counter-clockwise from east) of the +s direction."""
        return math.pi / 2.0 - math.radians(self.bearing_deg)

    def to_enu(self, s: np.ndarray | float, d: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        (sx, sy), (dx, dy) = self.us, self.ud
        s, d = np.asarray(s, dtype=float), np.asarray(d, dtype=float)
        return self.origin_x_m + s * sx + d * dx, self.origin_y_m + s * sy + d * dy

    def from_enu(
        self, x: np.ndarray | float, y: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        (sx, sy), (dx, dy) = self.us, self.ud
        ex = np.asarray(x, dtype=float) - self.origin_x_m
        ey = np.asarray(y, dtype=float) - self.origin_y_m
        return ex * sx + ey * sy, ex * dx + ey * dy


class OrchardWorld:
    """Ground plane plus solids; :meth:`cast` returns ranges and what each ray hit."""

    INTENSITY = {KIND_GROUND: 12, KIND_TRUNK: 45, KIND_OBSTACLE: 90, KIND_PERSON: 30}

    def __init__(self, frame: RowFrame, solids: list[Solid], ground_slope_deg: float = 0.0):
        self.frame = frame
        self.solids = tuple(solids)
        self.ground_slope_deg = float(ground_slope_deg)
        g = math.tan(math.radians(self.ground_slope_deg))
        sx, sy = frame.us
        # ground: z = g * s(x, y) = g * ((x - ox) sx + (y - oy) sy)  ->  n . p = c
        self._gn = np.array([-g * sx, -g * sy, 1.0])
        self._gc = -g * (frame.origin_x_m * sx + frame.origin_y_m * sy)
        self._grade = g
        arr = np.array(
            [(o.x_m, o.y_m, o.radius_m, o.z0_m, o.z1_m, o.kind, o.shape) for o in self.solids],
            dtype=float,
        ).reshape(-1, 7)
        self._solid_arr = arr
        self._solid_cols = np.ascontiguousarray(arr.T)  # (7, solids): one row per field
        # what the robot can run into (a crown is over its head)
        self.solid_mask = np.isin(self._solid_cols[5], (KIND_TRUNK, KIND_OBSTACLE, KIND_PERSON))

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_scenario(
        cls, scenario: object, *, trunk_height_m: float = 2.5, neighbour_rows: int = 0
    ) -> OrchardWorld:
        """The scenario's lane, trunks and obstacles (``neighbour_rows`` more rows each side)."""
        w = scenario.world  # type: ignore[attr-defined]
        L = float(scenario.row.width_m)  # type: ignore[attr-defined]
        frame = RowFrame(
            float(w.row_origin_enu_m[0]), float(w.row_origin_enu_m[1]), float(w.row_bearing_deg), L
        )
        g = math.tan(math.radians(float(w.ground_slope_deg)))
        solids: list[Solid] = []
        n_trees = int(math.floor(float(w.row_length_m) / float(w.tree_spacing_m) + 1e-9)) + 1
        s_trees = np.arange(n_trees) * float(w.tree_spacing_m)
        row_d = [L / 2.0 + k * L for k in range(neighbour_rows + 1)]
        row_d = row_d + [-d for d in row_d]
        gone = {L / 2.0: set(w.missing_left), -L / 2.0: set(w.missing_right)}
        for d in row_d:
            keep = [i for i in range(n_trees) if i not in gone.get(d, ())]
            xs, ys = frame.to_enu(s_trees[keep], np.full(len(keep), d))
            for s, x, y in zip(s_trees[keep], xs, ys, strict=True):
                z0 = g * s
                solids.append(
                    Solid(
                        float(x),
                        float(y),
                        float(w.trunk_radius_m),
                        z0,
                        z0 + trunk_height_m,
                        KIND_TRUNK,
                        False,
                        float(s),
                        float(d),
                    )
                )
        for ob in scenario.obstacles:  # type: ignore[attr-defined]
            s, d = float(ob.at[0]), float(ob.at[1])
            x, y = frame.to_enu(s, d)
            z0 = g * s
            solids.append(
                Solid(
                    float(x),
                    float(y),
                    float(ob.radius_m),
                    z0,
                    z0 + float(ob.height_m),
                    KIND_PERSON if ob.kind == "person" else KIND_OBSTACLE,
                    ob.shape == "box",
                    s,
                    d,
                )
            )
        return cls(frame, solids, float(w.ground_slope_deg))

    def ground_height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        s, _ = self.frame.from_enu(x, y)
        return self._grade * s

    @property
    def solid_columns(self) -> np.ndarray:
        """(7, solids): x, y, radius (half side of a box), z0, z1, kind, box; one row each."""
        return self._solid_cols

    @property
    def trunks(self) -> list[Solid]:
        return [o for o in self.solids if o.kind == KIND_TRUNK]

    @property
    def obstacles(self) -> list[Solid]:
        """Objects and people in the lane."""
        return [o for o in self.solids if o.kind in (KIND_OBSTACLE, KIND_PERSON)]

    # ------------------------------------------------------------------ ray casting

    def cast(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        max_range_m: float = 100.0,
        *,
        ray_group: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ranges (m, inf = nothing within ``max_range_m``) and kinds of (N, 3) unit rays.

        Solids are culled per group of ``ray_group`` consecutive rays (N must be a multiple),
        which is exact for any grouping and cheapest when a group's rays point nearly the same
        way (a VLP-16 firing block). Columns are read as they are: pass ``a.T`` of a (3, N)
        array to avoid strided access.
        """
        o = np.asarray(origins, dtype=np.float64)
        u = np.asarray(dirs, dtype=np.float64)
        if ray_group < 1 or u.shape[0] % ray_group:
            raise ValueError(f"{u.shape[0]} rays do not make groups of {ray_group}")
        rays = _Rays(*o.T, *u.T)
        gn = self._gn
        if self._grade == 0.0:  # level ground z = 0 (the same numbers, fewer passes)
            den, num = rays.uz, -rays.oz
        else:
            den = rays.ux * gn[0] + rays.uy * gn[1] + rays.uz * gn[2]
            num = self._gc - (rays.ox * gn[0] + rays.oy * gn[1] + rays.oz * gn[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = num / den
        hit = (den < -1e-9) & (tg > 0)
        best = np.where(hit, tg, np.inf)
        kind = np.where(hit, KIND_GROUND, KIND_NONE).astype(np.uint8)
        if len(self.solids) and len(best):
            self._cast_solids(rays, best, kind, max_range_m, ray_group)
        far = best > max_range_m
        best[far] = np.inf
        kind[far] = KIND_NONE
        return best, kind

    def _cast_solids(
        self, rays: _Rays, best: np.ndarray, kind: np.ndarray, max_range_m: float, group: int
    ) -> None:
        """Lower ``best`` (and set ``kind``) where a ray meets a solid before what it hit.

        Every (solid, ray) pair that the culling keeps is tested in one batch, cylinders and
        boxes each with their own parameters gathered per pair; on equal distances the solid
        listed first wins (as when they are tested one after the other).
        """
        overlap = _solid_group_overlap(self._solid_arr, rays, max_range_m, group)
        j, g = np.nonzero(overlap)
        ray = (g[:, None] * group + np.arange(group)).ravel()
        solid = np.repeat(j, group)
        shape = self._solid_cols[6, solid]
        if not shape.any():
            t = self._hit_pairs(rays, ray, solid, SHAPE_CYLINDER)
        else:
            t = np.empty(len(ray))
            for code in (SHAPE_CYLINDER, SHAPE_BOX, SHAPE_SPHEROID):
                one = shape == code
                if one.any():
                    t[one] = self._hit_pairs(rays, ray[one], solid[one], code)
        _keep_nearest(best, kind, ray, t, self._solid_cols[5, solid].astype(np.uint8))

    def _hit_pairs(self, rays: _Rays, ray: np.ndarray, solid: np.ndarray, shape: int) -> np.ndarray:
        """Distance along ``rays[ray[i]]`` to ``solid[i]`` (all of one shape)."""
        sub = _Rays(*(c[ray] for c in rays))
        cx, cy, size, z0, z1 = self._solid_cols[:5, solid]
        if shape == SHAPE_BOX:
            return _hit_boxes(sub, self.frame, cx, cy, size, z0, z1)
        if shape == SHAPE_SPHEROID:
            return _hit_spheroids(sub, cx, cy, size, z0, z1)
        return _hit_cylinders(sub, cx, cy, size, z0, z1)


class _Rays(NamedTuple):
    """Ray origins and unit directions, one array per component."""

    ox: np.ndarray
    oy: np.ndarray
    oz: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    uz: np.ndarray


def _solid_group_overlap(
    arr: np.ndarray, rays: _Rays, max_range_m: float, group: int
) -> np.ndarray:
    """(solids, ray groups) mask: may a ray of the group meet the solid?

    Seen from the centre of the ray origins' bounding box, a solid spans the bearings within
    ``half`` of ``theta`` (its bounding circle grown by the origins' spread); a group spans
    ``width`` around its first ray's bearing. A group can meet a solid only if the two
    intervals overlap, and only solids whose bounding circle starts within ``max_range_m``;
    every group may meet a solid whose bounding circle holds the sensor.
    """
    x_lo, x_hi = float(rays.ox.min()), float(rays.ox.max())
    y_lo, y_hi = float(rays.oy.min()), float(rays.oy.max())
    cx0, cy0 = 0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi)
    spread_m = 0.5 * math.hypot(x_hi - x_lo, y_hi - y_lo)
    dx, dy = arr[:, 0] - cx0, arr[:, 1] - cy0
    dist_m = np.hypot(dx, dy)
    bound_m = arr[:, 2] * np.where(arr[:, 6] == SHAPE_BOX, math.sqrt(2.0), 1.0) + spread_m + 0.02
    theta = np.arctan2(dy, dx)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.where(dist_m > bound_m, np.arcsin(np.clip(bound_m / dist_m, 0, 1)), np.pi)
    phi = np.arctan2(rays.uy, rays.ux).reshape(-1, group)
    centre = phi[:, 0]
    width = _abs_angle(phi - centre[:, None]).max(axis=1)
    overlap = _abs_angle(theta[:, None] - centre[None, :]) <= half[:, None] + width[None, :]
    overlap |= (half >= np.pi)[:, None]
    overlap &= (dist_m - bound_m <= max_range_m)[:, None]
    return overlap


def _hit_cylinders(
    r: _Rays, cx: np.ndarray, cy: np.ndarray, rad: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> np.ndarray:
    """Distance along each ray to its vertical cylinder (side or top cap; inf = missed)."""
    ox, oy = r.ox - cx, r.oy - cy
    a = r.ux * r.ux + r.uy * r.uy
    b = ox * r.ux + oy * r.uy
    c = ox * ox + oy * oy - rad * rad
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        ts = (-b - np.sqrt(disc)) / a
        z = r.oz + ts * r.uz
        side = (disc >= 0) & (a > 1e-12) & (ts > 0) & (z >= z0) & (z <= z1) & (c > 0)
        t = np.where(side, ts, np.inf)
        # top cap, for rays looking down onto it
        tc = (z1 - r.oz) / r.uz
        px, py = ox + tc * r.ux, oy + tc * r.uy
        cap = (r.uz < 0) & (tc > 0) & (px * px + py * py <= rad * rad) & (tc < t)
    return np.where(cap, tc, t)


def _hit_spheroids(
    r: _Rays, cx: np.ndarray, cy: np.ndarray, rad: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> np.ndarray:
    """Distance along each ray to its spheroid (horizontal radius ``rad`` between ``z0`` and
    ``z1``; inf = missed, or the ray starts inside it): heights scaled so it is a sphere."""
    k = rad / (0.5 * (z1 - z0))
    ox, oy, oz = r.ox - cx, r.oy - cy, (r.oz - 0.5 * (z0 + z1)) * k
    uz = r.uz * k
    a = r.ux * r.ux + r.uy * r.uy + uz * uz
    b = ox * r.ux + oy * r.uy + oz * uz
    c = ox * ox + oy * oy + oz * oz - rad * rad
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / a
    return np.where((disc >= 0) & (c > 0) & (t > 0), t, np.inf)


def _hit_boxes(
    r: _Rays,
    frame: RowFrame,
    cx: np.ndarray,
    cy: np.ndarray,
    half_side: np.ndarray,
    z0: np.ndarray,
    z1: np.ndarray,
) -> np.ndarray:
    """Distance along each ray to its row-aligned box (inf = missed): a slab test in the row
    frame (s, d, z), ignoring NaN slabs (a ray in a face plane)."""
    (sx, sy), (dx, dy) = frame.us, frame.ud
    px, py = r.ox - cx, r.oy - cy
    axes = (
        (px * sx + py * sy, r.ux * sx + r.uy * sy, -half_side, half_side),
        (px * dx + py * dy, r.ux * dx + r.uy * dy, -half_side, half_side),
        (r.oz, r.uz, z0, z1),
    )
    t_in = np.full(len(r.ox), np.nan)
    t_out = np.full(len(r.ox), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, lu, b_min, b_max in axes:
            t1, t2 = (b_min - lo) / lu, (b_max - lo) / lu
            t_in = np.fmax(t_in, np.minimum(t1, t2))
            t_out = np.fmin(t_out, np.maximum(t1, t2))
    hit = (t_in <= t_out) & (t_in > 0)
    return np.where(hit, t_in, np.inf)


def _keep_nearest(
    best: np.ndarray, kind: np.ndarray, ray: np.ndarray, t: np.ndarray, t_kind: np.ndarray
) -> None:
    """best[ray] = min(best[ray], t) and its kind; a ray may repeat (the earliest wins ties)."""
    before = best[ray]
    np.minimum.at(best, ray, t)
    win = np.flatnonzero((t < before) & (t == best[ray]))  # pairs that set their ray's best
    if len(win):
        r = ray[win]
        first = np.full(len(best), len(t), dtype=np.intp)
        np.minimum.at(first, r, win)  # of several (equal distances), the earliest pair
        kind[r] = t_kind[first[r]]


def _abs_angle(a: np.ndarray) -> np.ndarray:
    """|a| wrapped into [0, pi] for angles a in (-2 pi, 2 pi) (differences of bearings)."""
    a = np.abs(a)
    return np.minimum(a, 2 * math.pi - a)

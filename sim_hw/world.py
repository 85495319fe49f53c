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
step against dozens of trunks cost a fraction of a millisecond. A scene of many solids is cast
nearest first, in shells: a ray that already hit something nearer, that passes over a solid's
top or under its bottom where it comes to it, or that has left the solids' heights, is not
tested against the farther solids, so what the sensor cannot see costs little.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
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

    def scattered(self, sd_m: float, seed: int) -> OrchardWorld:
        """The same world with each trunk moved off its planned place by a normal draw of
        ``sd_m`` (1 sigma) east and north (so along and across any row), seeded: the map
        keeps the planned places. The draws follow the trunks' order and do not depend on the
        world's frame, so a seed gives one orchard (a resumed block run's too)."""
        if sd_m <= 0:
            return self
        trunks = [i for i, o in enumerate(self.solids) if o.kind == KIND_TRUNK]
        off = np.random.default_rng(seed).normal(0.0, sd_m, size=(len(trunks), 2))
        solids = list(self.solids)
        g = self._grade
        for (de, dn), i in zip(off, trunks, strict=True):
            o = solids[i]
            x, y = o.x_m + float(de), o.y_m + float(dn)
            s, d = (float(v) for v in self.frame.from_enu(x, y))
            z0 = g * s
            solids[i] = dataclasses.replace(
                o, x_m=float(x), y_m=float(y), z0_m=z0, z1_m=z0 + (o.z1_m - o.z0_m), s_m=s, d_m=d
            )
        return OrchardWorld(self.frame, solids, self.ground_slope_deg)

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
        with np.errstate(divide="ignore", invalid="ignore"):  # every step below: inf, NaN fail
            return self._cast(np.concatenate([o.T, u.T]), max_range_m, ray_group)

    def _cast(
        self, cols: np.ndarray, max_range_m: float, ray_group: int
    ) -> tuple[np.ndarray, np.ndarray]:
        rays = _Rays(*cols)
        gn = self._gn
        if self._grade == 0.0:  # level ground z = 0 (the same numbers, fewer passes)
            den, num = rays.uz, -rays.oz
        else:
            den = rays.ux * gn[0] + rays.uy * gn[1] + rays.uz * gn[2]
            num = self._gc - (rays.ox * gn[0] + rays.oy * gn[1] + rays.oz * gn[2])
        tg = num / den
        hit = (den < -1e-9) & (tg > 0)
        best = np.where(hit, tg, np.inf)
        kind = np.where(hit, KIND_GROUND, KIND_NONE).astype(np.uint8)
        if len(self.solids) and len(best):
            self._cast_solids(cols, best, kind, max_range_m, ray_group)
        far = best > max_range_m
        np.copyto(best, np.inf, where=far)
        np.copyto(kind, KIND_NONE, where=far)
        return best, kind

    def _cast_solids(
        self, cols: np.ndarray, best: np.ndarray, kind: np.ndarray, max_range_m: float, group: int
    ) -> None:
        """Lower ``best`` (and set ``kind``) where a ray meets a solid before what it hit.

        The solids are taken nearest first, in shells (:func:`_shells`); in each shell every
        (solid, ray) pair that the culling keeps is tested in one batch, each shape with its
        own parameters gathered per pair. The culling: the solid's bearings against the
        group's (:func:`_solid_group_pairs`), then what the group's rays, and each ray, can
        still reach (:class:`_Reach`): not past what they hit already (the ground, a nearer
        shell's solid), not above the solid's top nor below its bottom where the ray comes to
        it. On equal distances the solid listed first wins, and the ground wins over any solid
        (as when the ground then each solid are tested one after the other).
        """
        rays = _Rays(*cols)
        cull = _solid_group_pairs(self._solid_arr, rays, max_range_m, group)
        who = np.full(len(best), -1, dtype=np.intp)  # the solid that set a ray's best, or -1
        shell_of, shells = _shells(cull.near_m)
        if shells == 1:  # a scene of a few dozen solids: cheaper to test every pair
            self._hit_groups(cols, cull.solid, cull.group, group, best, kind, who)
            return
        reach = _Reach.of(rays)
        top_m = float(self._solid_cols[4].max())
        for k in range(shells):
            # a nearer shell's hits may hide this one from whole groups, or from single rays
            reach_m = reach.reach_m(best, top_m, max_range_m)
            j, g = cull.solid, cull.group
            group_m = reach_m.reshape(-1, group).max(axis=1)
            mine = (shell_of[j] == k) & (cull.near_m[j] <= group_m[g])
            keep = partial(
                reach.may_meet, near_m=cull.near_m, cols=self._solid_cols, reach_m=reach_m
            )
            self._hit_groups(cols, j[mine], g[mine], group, best, kind, who, keep)

    def _hit_groups(
        self,
        cols: np.ndarray,
        j: np.ndarray,
        g: np.ndarray,
        group: int,
        best: np.ndarray,
        kind: np.ndarray,
        who: np.ndarray,
        keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """Test every ray of group ``g[i]`` against solid ``j[i]`` (those that ``keep(ray,
        solid)`` keeps) and keep the nearest hits (:func:`_keep_nearest`)."""
        if not len(j):
            return
        ray = (g[:, None] * group + np.arange(group)).ravel()
        solid = np.repeat(j, group)
        if keep is not None:
            mask = keep(ray, solid)
            ray, solid = ray[mask], solid[mask]
        if len(ray):
            t = self._hit_shapes(cols, ray, solid)
            _keep_nearest(best, kind, who, ray, solid, t, self._solid_cols[5])

    def _hit_shapes(self, cols: np.ndarray, ray: np.ndarray, solid: np.ndarray) -> np.ndarray:
        """Distance along ray ``ray[i]`` to ``solid[i]`` (inf = missed), any shapes."""
        shape = self._solid_cols[6, solid]
        if not shape.any():
            return self._hit_pairs(cols, ray, solid, SHAPE_CYLINDER)
        t = np.empty(len(ray))
        for code in (SHAPE_CYLINDER, SHAPE_BOX, SHAPE_SPHEROID):
            one = shape == code
            if one.any():
                t[one] = self._hit_pairs(cols, ray[one], solid[one], code)
        return t

    def _hit_pairs(
        self, cols: np.ndarray, ray: np.ndarray, solid: np.ndarray, shape: int
    ) -> np.ndarray:
        """Distance along ray ``ray[i]`` (``cols``: (6, rays), origins then directions) to
        ``solid[i]`` (all of one shape)."""
        sub = _Rays(*cols[:, ray])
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


WIDE_GROUP_RAD = 0.1  # a group of rays wider than this may meet any solid


class _Cull(NamedTuple):
    """The (solid, group of rays) pairs that may meet, and how far from the rays each solid
    starts."""

    solid: np.ndarray  # (pairs,) solid index
    group: np.ndarray  # (pairs,) group index
    near_m: np.ndarray  # (solids,) horizontal distance below which no ray meets the solid


def _solid_group_pairs(arr: np.ndarray, rays: _Rays, max_range_m: float, group: int) -> _Cull:
    """The (solid, ray group) pairs in which a ray of the group may meet the solid.

    Seen from the centre of the ray origins' bounding box, a solid spans the bearings within
    ``half`` of the bearing ``theta`` to its centre (its bounding circle grown by the origins'
    spread); a group spans ``w`` around its first ray's bearing ``phi`` (``w`` from the least
    cosine between that ray's horizontal direction and another's). A group can meet a solid
    only if the two intervals overlap: with the groups sorted by ``phi``, each solid's groups
    are those whose ``phi`` lies within ``half + w_max`` of ``theta`` (``w_max``: the widest
    group's ``w``; found by binary search, never a solids x groups table). A group wider than
    ``WIDE_GROUP_RAD`` may meet any solid, and so may every group a solid whose bounding
    circle holds the sensor. Only solids whose bounding circle starts within ``max_range_m``.
    """
    x_lo, x_hi = float(rays.ox.min()), float(rays.ox.max())
    y_lo, y_hi = float(rays.oy.min()), float(rays.oy.max())
    cx0, cy0 = 0.5 * (x_lo + x_hi), 0.5 * (y_lo + y_hi)
    spread_m = 0.5 * math.hypot(x_hi - x_lo, y_hi - y_lo)
    dx, dy = arr[:, 0] - cx0, arr[:, 1] - cy0
    dist_m = np.hypot(dx, dy)
    bound_m = arr[:, 2] * np.where(arr[:, 6] == SHAPE_BOX, math.sqrt(2.0), 1.0) + spread_m + 0.02
    near_m = dist_m - bound_m
    half = np.where(near_m > 0.0, np.arcsin(np.minimum(bound_m / dist_m, 1.0)), np.pi)
    in_range = near_m <= max_range_m
    # the groups: each ray's horizontal direction against its group's first ray's
    ux, uy = rays.ux.reshape(-1, group), rays.uy.reshape(-1, group)
    norm = np.sqrt(ux * ux + uy * uy)
    cx, cy = ux[:, 0] / norm[:, 0], uy[:, 0] / norm[:, 0]
    cos_i = (ux * cx[:, None] + uy * cy[:, None]) / norm
    # a ray with no horizontal direction meets only the solids over its origin (every group's)
    cos_w = np.where(norm > 0.0, cos_i, 1.0).min(axis=1)
    width = np.arccos(np.clip(cos_w, -1.0, 1.0))
    wide = ~(width <= WIDE_GROUP_RAD) | ~(norm[:, 0] > 0.0)  # (NaN: undefined, wide)
    narrow = np.flatnonzero(~wide)
    phi = np.arctan2(cy[narrow], cx[narrow])
    order = np.argsort(phi)
    ext = np.concatenate([phi[order], phi[order] + 2 * np.pi])  # once round, and again
    reach = half + (float(width[narrow].max()) if len(narrow) else 0.0) + 1e-9
    theta = np.arctan2(dy, dx)
    start = np.mod(theta - reach + np.pi, 2 * np.pi) - np.pi  # in [-pi, pi)
    lo = np.searchsorted(ext, start, side="left")
    hi = np.searchsorted(ext, start + 2 * reach, side="right")
    count = np.where(reach >= np.pi, len(narrow), np.minimum(hi - lo, len(narrow)))
    count = np.where(in_range, count, 0)
    solid = np.repeat(np.arange(len(arr)), count)
    first = np.repeat(np.where(reach >= np.pi, 0, lo) - (np.cumsum(count) - count), count)
    k = first + np.arange(len(solid))
    groups = narrow[order[k % max(len(narrow), 1)]]
    wide_g = np.flatnonzero(wide)
    if len(wide_g):
        near = np.flatnonzero(in_range)
        solid = np.concatenate([solid, np.repeat(near, len(wide_g))])
        groups = np.concatenate([groups, np.tile(wide_g, len(near))])
    return _Cull(solid, groups, near_m)


SHELL_SOLIDS = 64  # the nearest shell's solids
SHELL_GROWTH = 2  # each next shell holds this many times as many


def _shells(near_m: np.ndarray) -> tuple[np.ndarray, int]:
    """Each solid's shell (0 the nearest) and how many: the ``SHELL_SOLIDS`` nearest solids,
    then ``SHELL_GROWTH`` times as many, and so on."""
    n = len(near_m)
    shell_of = np.zeros(n, dtype=np.intp)
    if n <= SHELL_SOLIDS:
        return shell_of, 1
    order = np.argsort(near_m, kind="stable")
    lo, size, k = 0, SHELL_SOLIDS, 0
    while lo < n:
        shell_of[order[lo : lo + size]] = k
        lo, size, k = lo + size, SHELL_GROWTH * size, k + 1
    return shell_of, k


class _Reach(NamedTuple):
    """Per ray: its origin's height, its vertical direction, its horizontal share of length
    and its rise per horizontal metre (+-inf for a vertical ray)."""

    oz: np.ndarray
    uz: np.ndarray
    flat: np.ndarray
    slope: np.ndarray

    @classmethod
    def of(cls, rays: _Rays) -> _Reach:
        flat = np.sqrt(rays.ux * rays.ux + rays.uy * rays.uy)
        return cls(rays.oz, rays.uz, flat, rays.uz / flat)

    def reach_m(self, best: np.ndarray, top_m: float, max_range_m: float) -> np.ndarray:
        """How far each ray can still meet a solid, horizontally: not past what it hit
        (``best``), nor where it rises above every solid's top (``top_m``), nor past the range
        limit."""
        rise = np.where(self.uz > 0.0, (top_m - self.oz) / self.uz, np.inf)
        return np.minimum(np.minimum(best, rise), max_range_m) * self.flat

    def may_meet(
        self,
        ray: np.ndarray,
        solid: np.ndarray,
        *,
        near_m: np.ndarray,
        cols: np.ndarray,
        reach_m: np.ndarray,
    ) -> np.ndarray:
        """Whether ray ``ray[i]`` may still meet ``solid[i]``, which no ray meets closer than
        ``near_m`` horizontally: not if that is beyond the ray's reach (``reach_m``, from
        :meth:`reach_m`), nor if where the ray comes within ``near_m`` it is already above the
        solid's top (rising) or below its bottom (falling; ``cols``: the solid columns). A
        vertical ray: only a solid around its origin (``near_m <= 0``)."""
        near = near_m[solid]
        keep = near <= reach_m[ray]
        slope = self.slope[ray]
        z_m = self.oz[ray] + np.maximum(near, 0.0) * slope  # NaN: a vertical ray at its origin
        keep &= ~((slope > 0.0) & (z_m > cols[4, solid]))
        keep &= ~((slope < 0.0) & (z_m < cols[3, solid]))
        return keep


def _hit_cylinders(
    r: _Rays, cx: np.ndarray, cy: np.ndarray, rad: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> np.ndarray:
    """Distance along each ray to its vertical cylinder (side or top cap; inf = missed)."""
    ox, oy = r.ox - cx, r.oy - cy
    a = r.ux * r.ux + r.uy * r.uy
    b = ox * r.ux + oy * r.uy
    c = ox * ox + oy * oy - rad * rad
    disc = b * b - a * c
    ts = (-b - np.sqrt(disc)) / a
    z = r.oz + ts * r.uz
    side = (disc >= 0) & (a > 1e-12) & (ts > 0) & (z >= z0) & (z <= z1) & (c > 0)
    t = np.where(side, ts, np.inf)
    above = r.oz > z1
    if not above.any():  # no ray starts above its cylinder: none can come down onto the cap
        return t
    # top cap, for rays looking down onto it (from above it: tc > 0 with uz < 0)
    tc = (z1 - r.oz) / r.uz
    px, py = ox + tc * r.ux, oy + tc * r.uy
    cap = above & (r.uz < 0) & (px * px + py * py <= rad * rad) & (tc < t)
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
    for lo, lu, b_min, b_max in axes:
        t1, t2 = (b_min - lo) / lu, (b_max - lo) / lu
        t_in = np.fmax(t_in, np.minimum(t1, t2))
        t_out = np.fmin(t_out, np.maximum(t1, t2))
    hit = (t_in <= t_out) & (t_in > 0)
    return np.where(hit, t_in, np.inf)


def _keep_nearest(
    best: np.ndarray,
    kind: np.ndarray,
    who: np.ndarray,
    ray: np.ndarray,
    solid: np.ndarray,
    t: np.ndarray,
    solid_kind: np.ndarray,
) -> None:
    """best[ray] = min(best[ray], t), with its kind and its solid (``who``); a ray may repeat.
    On equal distances the solid listed first wins, and what ``who`` gives -1 (the ground)
    wins over any solid."""
    before = best[ray]
    cand = np.flatnonzero((t < before) | ((t == before) & (solid < who[ray])))
    if not len(cand):
        return
    r, tc = ray[cand], t[cand]
    np.minimum.at(best, r, tc)
    win = cand[tc == best[r]]  # pairs that set their ray's best
    r = ray[win]
    first = np.full(len(best), np.iinfo(np.intp).max, dtype=np.intp)
    np.minimum.at(first, r, solid[win])  # of several (equal distances), the first listed
    who[r] = first[r]
    kind[r] = solid_kind[first[r]].astype(np.uint8)

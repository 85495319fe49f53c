"""The simulated orchard: ground, tree trunks and obstacles, and vectorized ray casting.

Built from a scenario (``mower_ctl.config.scenario.Scenario``): the lane's row frame (s along
the row, d lateral, positive to the left) is placed in the local ENU frame by
``world.row_origin_enu_m`` and ``world.row_bearing_deg`` (the +s direction, clockwise from
north). Trunks are vertical cylinders every ``tree_spacing_m`` along s in [0, row_length_m] at
d = +-L/2; obstacles are cylinders or boxes (a square of side 2 r, aligned with the row) of
their height standing on the ground; the ground is a plane rising ``ground_slope_deg`` along +s.

Ray casting is vectorized: the ground for every ray at once, and each solid only for the rays
whose horizontal bearing falls inside the solid's angular extent seen from the sensor (found
by binary search over the sorted ray bearings), so a revolution of 29k rays against dozens of
trunks costs a few milliseconds.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

KIND_NONE = 0
KIND_GROUND = 1
KIND_TRUNK = 2
KIND_OBSTACLE = 3


@dataclass(frozen=True, slots=True)
class Solid:
    """A vertical cylinder (``box`` False) or a row-aligned box of half side ``radius_m``."""

    x_m: float  # centre, ENU
    y_m: float
    radius_m: float
    z0_m: float  # bottom (ground height at the centre)
    z1_m: float  # top
    kind: int
    box: bool = False
    s_m: float = math.nan  # centre in the row frame (for tests and reports)
    d_m: float = math.nan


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

    INTENSITY = {KIND_GROUND: 12, KIND_TRUNK: 45, KIND_OBSTACLE: 90}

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
            [(o.x_m, o.y_m, o.radius_m, o.z0_m, o.z1_m, o.kind, o.box) for o in self.solids],
            dtype=float,
        ).reshape(-1, 7)
        self._solid_arr = arr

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
        for d in row_d:
            xs, ys = frame.to_enu(s_trees, np.full(n_trees, d))
            for s, x, y in zip(s_trees, xs, ys, strict=True):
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
                    KIND_OBSTACLE,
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
    def trunks(self) -> list[Solid]:
        return [o for o in self.solids if o.kind == KIND_TRUNK]

    @property
    def obstacles(self) -> list[Solid]:
        return [o for o in self.solids if o.kind == KIND_OBSTACLE]

    # ------------------------------------------------------------------ ray casting

    def cast(
        self, origins: np.ndarray, dirs: np.ndarray, max_range_m: float = 100.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ranges (m, inf = nothing within ``max_range_m``) and kinds of (N, 3) unit rays."""
        o = np.asarray(origins, dtype=np.float64)
        u = np.asarray(dirs, dtype=np.float64)
        n = u.shape[0]
        best = np.full(n, np.inf)
        kind = np.zeros(n, dtype=np.uint8)
        # ground plane, every ray
        den = u @ self._gn
        num = self._gc - o @ self._gn
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = num / den
        hit = (den < -1e-9) & (tg > 0)
        best[hit] = tg[hit]
        kind[hit] = KIND_GROUND
        if len(self.solids):
            self._cast_solids(o, u, best, kind)
        far = best > max_range_m
        best[far] = np.inf
        kind[far] = KIND_NONE
        return best, kind

    def _cast_solids(
        self, o: np.ndarray, u: np.ndarray, best: np.ndarray, kind: np.ndarray
    ) -> None:
        cx0, cy0 = float(o[:, 0].mean()), float(o[:, 1].mean())
        spread = float(np.max(np.hypot(o[:, 0] - cx0, o[:, 1] - cy0))) if len(o) else 0.0
        phi = np.arctan2(u[:, 1], u[:, 0])
        order = np.argsort(phi, kind="stable")
        phi_sorted = phi[order]
        arr = self._solid_arr
        dx, dy = arr[:, 0] - cx0, arr[:, 1] - cy0
        dist = np.hypot(dx, dy)
        bound = arr[:, 2] * np.where(arr[:, 6] > 0, math.sqrt(2.0), 1.0) + spread + 0.02
        theta = np.arctan2(dy, dx)
        with np.errstate(invalid="ignore"):
            half = np.where(dist > bound, np.arcsin(np.clip(bound / dist, 0, 1)), np.pi)
        for j in range(arr.shape[0]):
            if half[j] >= np.pi:
                cand = order
            else:
                lo, hi = theta[j] - half[j], theta[j] + half[j]
                parts = []
                for a, b in _wrapped_intervals(lo, hi):
                    i0 = int(np.searchsorted(phi_sorted, a, side="left"))
                    i1 = int(np.searchsorted(phi_sorted, b, side="right"))
                    if i1 > i0:
                        parts.append(order[i0:i1])
                if not parts:
                    continue
                cand = parts[0] if len(parts) == 1 else np.concatenate(parts)
            t = (
                self._hit_box(j, o[cand], u[cand])
                if arr[j, 6] > 0
                else self._hit_cyl(j, o[cand], u[cand])
            )
            closer = t < best[cand]
            if np.any(closer):
                idx = cand[closer]
                best[idx] = t[closer]
                kind[idx] = int(arr[j, 5])

    def _hit_cyl(self, j: int, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        cx, cy, r, z0, z1 = self._solid_arr[j, :5]
        ox, oy = o[:, 0] - cx, o[:, 1] - cy
        a = u[:, 0] ** 2 + u[:, 1] ** 2
        b = ox * u[:, 0] + oy * u[:, 1]
        c = ox**2 + oy**2 - r * r
        disc = b * b - a * c
        t = np.full(len(u), np.inf)
        with np.errstate(invalid="ignore", divide="ignore"):
            ts = (-b - np.sqrt(disc)) / a
            z = o[:, 2] + ts * u[:, 2]
            side = (disc >= 0) & (a > 1e-12) & (ts > 0) & (z >= z0) & (z <= z1) & (c > 0)
            t[side] = ts[side]
            # top cap, for rays looking down onto it
            tc = (z1 - o[:, 2]) / u[:, 2]
            px, py = ox + tc * u[:, 0], oy + tc * u[:, 1]
            cap = (u[:, 2] < 0) & (tc > 0) & (px * px + py * py <= r * r) & (tc < t)
        t[cap] = tc[cap]
        return t

    def _hit_box(self, j: int, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        cx, cy, h, z0, z1 = self._solid_arr[j, :5]
        (sx, sy), (dx, dy) = self.frame.us, self.frame.ud
        px, py = o[:, 0] - cx, o[:, 1] - cy
        lo = np.stack([px * sx + py * sy, px * dx + py * dy, o[:, 2]], axis=1)
        lu = np.stack([u[:, 0] * sx + u[:, 1] * sy, u[:, 0] * dx + u[:, 1] * dy, u[:, 2]], axis=1)
        bmin = np.array([-h, -h, z0])
        bmax = np.array([h, h, z1])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (bmin - lo) / lu
            t2 = (bmax - lo) / lu
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmin <= tmax) & (tmin > 0)
        return np.where(hit, tmin, np.inf)


def _wrapped_intervals(lo: float, hi: float) -> list[tuple[float, float]]:
    """[lo, hi] on the circle as intervals inside [-pi, pi]."""
    out = []
    if lo < -math.pi:
        out.append((lo + 2 * math.pi, math.pi))
        lo = -math.pi
    if hi > math.pi:
        out.append((-math.pi, hi - 2 * math.pi))
        hi = math.pi
    out.append((lo, hi))
    return out

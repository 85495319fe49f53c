"""The mowed area as a raster in the local frame, the mowable area, coverage and gaps.

Cells of ``CELL_M`` over the boundary's bounding box. The mowable area: every lane between
its trunk lines (each row's chord, produced to the lane's ends where a row is shorter) less
``mission.trunk_clearance_m`` from each, less the keep-outs and the
discs the caller names (obstacles, grown by what the robot keeps from them). The blade cuts
``mission.cut_width_m`` across the heading, centred on the reference point; each step of the
path with the blade on marks the cells whose centres lie in the rectangle it sweeps.

Coverage = mowed mowable cells / mowable cells. A gap is a connected set of mowable cells
left unmowed; its width is twice the largest distance from one of its cells to the nearest
cell outside it (the widest disc it holds), so a sliver along an edge is narrow however long.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from shapely import Polygon
from shapely.ops import unary_union

from mower_ctl.mission.plan import MissionPlan

CELL_M = 0.1


@dataclass(frozen=True, slots=True)
class Gap:
    x_m: float  # its widest point, ENU
    y_m: float
    width_m: float
    area_m2: float


def mowable_area(plan: MissionPlan, clearance_m: float, discs=()) -> shapely.Geometry:
    """Lanes less the trunk clearance, keep-outs and discs ((x, y, r) in ENU)."""
    parts = [lane.band_polygon(clearance_m) for lane in plan.lanes]
    area = unary_union(parts)
    holes = [k.polygon for k in plan.map.keepouts]
    holes += [shapely.Point(x, y).buffer(r) for x, y, r in discs]
    return area.difference(unary_union(holes)) if holes else area


class MowedRaster:
    def __init__(self, plan: MissionPlan, cut_width_m: float, mowable: shapely.Geometry):
        x0, y0, x1, y1 = plan.map.boundary.polygon.bounds
        self.x0, self.y0 = x0, y0
        self.nx = int(math.ceil((x1 - x0) / CELL_M))
        self.ny = int(math.ceil((y1 - y0) / CELL_M))
        self.half_cut_m = cut_width_m / 2.0
        self.mowed = np.zeros((self.ny, self.nx), dtype=bool)
        cx = x0 + (np.arange(self.nx) + 0.5) * CELL_M
        cy = y0 + (np.arange(self.ny) + 0.5) * CELL_M
        gx, gy = np.meshgrid(cx, cy)
        self.mowable = shapely.contains_xy(mowable, gx, gy)
        self.frame_datum = plan.map.frame

    def sweep(self, xy: np.ndarray) -> None:
        """Mark what the blade swept along a path ((N, 2) ENU, the blade on throughout)."""
        for a, b in zip(xy[:-1], xy[1:], strict=True):
            self._step(a, b)

    def _step(self, a: np.ndarray, b: np.ndarray) -> None:
        d = b - a
        length = float(math.hypot(d[0], d[1]))
        if length < 1e-9:
            return
        u = d / length
        h = self.half_cut_m
        reach = h + length
        lo_x = max(0, int((min(a[0], b[0]) - h - self.x0) / CELL_M) - 1)
        hi_x = min(self.nx, int((max(a[0], b[0]) + h - self.x0) / CELL_M) + 2)
        lo_y = max(0, int((min(a[1], b[1]) - h - self.y0) / CELL_M) - 1)
        hi_y = min(self.ny, int((max(a[1], b[1]) + h - self.y0) / CELL_M) + 2)
        if lo_x >= hi_x or lo_y >= hi_y or reach <= 0:
            return
        cx = self.x0 + (np.arange(lo_x, hi_x) + 0.5) * CELL_M - a[0]
        cy = self.y0 + (np.arange(lo_y, hi_y) + 0.5) * CELL_M - a[1]
        gx, gy = np.meshgrid(cx, cy)
        along = gx * u[0] + gy * u[1]
        across = -gx * u[1] + gy * u[0]
        hit = (along >= 0.0) & (along <= length) & (np.abs(across) <= h)
        self.mowed[lo_y:hi_y, lo_x:hi_x] |= hit

    @property
    def coverage_fraction(self) -> float:
        total = int(self.mowable.sum())
        return float((self.mowed & self.mowable).sum() / total) if total else 0.0

    def gaps(self, min_width_m: float = 0.0) -> list[Gap]:
        """The unmowed parts of the mowable area, widest first (those at least min_width_m)."""
        left = self.mowable & ~self.mowed
        labels, n = ndimage.label(left)
        if n == 0:
            return []
        dist = ndimage.distance_transform_edt(left) * CELL_M
        out = []
        for k, sl in enumerate(ndimage.find_objects(labels), start=1):
            mask = labels[sl] == k
            dk = np.where(mask, dist[sl], 0.0)
            iy, ix = np.unravel_index(int(np.argmax(dk)), dk.shape)
            width = 2.0 * float(dk[iy, ix]) - CELL_M  # the disc's centre cell counts half
            if width < min_width_m:
                continue
            out.append(
                Gap(
                    self.x0 + (sl[1].start + ix + 0.5) * CELL_M,
                    self.y0 + (sl[0].start + iy + 0.5) * CELL_M,
                    max(width, CELL_M),
                    float(mask.sum()) * CELL_M * CELL_M,
                )
            )
        return sorted(out, key=lambda g: -g.width_m)

    def largest_gap_m(self) -> float:
        g = self.gaps()
        return g[0].width_m if g else 0.0

    def image(self) -> np.ndarray:
        """0 outside the mowable area, 1 mowable and unmowed, 2 mowed (rows: y up)."""
        return np.where(self.mowable, 1 + (self.mowed & self.mowable), 0).astype(np.uint8)

    def extent(self) -> tuple[float, float, float, float]:
        return (self.x0, self.x0 + self.nx * CELL_M, self.y0, self.y0 + self.ny * CELL_M)

    def geojson(self, min_gap_m: float = 0.0) -> dict:
        """The mowed area (a MultiPolygon of runs of cells) and the gaps, in WGS84."""
        boxes = []
        for iy in range(self.ny):
            row = self.mowed[iy]
            if not row.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
            y0 = self.y0 + iy * CELL_M
            for s, e in zip(edges[::2], edges[1::2], strict=True):
                x0 = self.x0 + s * CELL_M
                boxes.append(shapely.box(x0, y0, self.x0 + e * CELL_M, y0 + CELL_M))
        mowed = unary_union(boxes) if boxes else Polygon()
        frame = self.frame_datum

        def lonlat(x: float, y: float) -> list[float]:
            lat, lon, _ = frame.to_geodetic(x, y, 0.0)
            return [round(lon, 9), round(lat, 9)]

        polys = getattr(mowed, "geoms", [mowed]) if not mowed.is_empty else []
        coords = [
            [[lonlat(x, y) for x, y in p.exterior.coords]]
            + [[lonlat(x, y) for x, y in r.coords] for r in p.interiors]
            for p in polys
        ]
        feats = [
            {
                "type": "Feature",
                "properties": {"kind": "mowed", "coverage_fraction": self.coverage_fraction},
                "geometry": {"type": "MultiPolygon", "coordinates": coords},
            }
        ]
        for g in self.gaps(min_gap_m):
            feats.append(
                {
                    "type": "Feature",
                    "properties": {"kind": "gap", "width_m": g.width_m, "area_m2": g.area_m2},
                    "geometry": {"type": "Point", "coordinates": lonlat(g.x_m, g.y_m)},
                }
            )
        return {"type": "FeatureCollection", "features": feats}


def plan_sweep_xy(plan: MissionPlan, step_m: float = 0.1) -> list[np.ndarray]:
    """The passes' lines as the blade would follow them exactly (ENU), one array each."""
    out = []
    for p in plan.passes:
        (x0, y0, _), (x1, y1, _) = p.start_pose(), p.end_pose()
        n = max(1, math.ceil(p.length_m / step_m))
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        out.append(np.array([x0, y0]) * (1 - t) + np.array([x1, y1]) * t)
    return out

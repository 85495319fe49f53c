"""Synthetic orchard blocks as GeoJSON maps (the tests' and the benchmark's blocks, the example).

A block is described in its own frame (s along the rows from the first trunk of row 0,
d to the left), placed on the Earth by a datum and the rows' bearing, and written as the
GeoJSON a grower would draw (mower_ctl.mission.geomap): rows, the boundary around them
with room for a headland, keep-outs, a park point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mower_ctl.geo import LocalFrame, RowFrame


@dataclass(frozen=True)
class BlockSpec:
    lanes: int = 3
    lane_width_m: float | Sequence[float] = 3.0
    row_length_m: float | Sequence[float] = 12.0  # per row
    row_start_m: float | Sequence[float] = 0.0  # s of each row's first trunk
    row_angle_deg: float | Sequence[float] = 0.0  # each row's turn off the block's bearing (ccw)
    bearing_deg: float = 30.0
    datum: tuple[float, float, float] = (36.2, 117.1, 150.0)  # lat, lon, h
    tree_spacing_m: float = 2.0
    trunk_radius_m: float = 0.1
    missing: dict[int, list[int]] = field(default_factory=dict)  # row -> tree indices
    headland_m: float = 4.0  # boundary this far beyond the row ends
    side_margin_m: float = 2.0  # and beside the outer rows
    keepouts_sd: tuple[tuple[tuple[float, float], ...], ...] = ()
    reverse_rows: tuple[int, ...] = ()  # rows drawn from their last trunk to their first
    datum_property: bool = True


def _each(v: float | Sequence[float], n: int) -> list[float]:
    return [float(v)] * n if isinstance(v, (int, float)) else [float(x) for x in v]


def row_lines_sd(spec: BlockSpec) -> list[np.ndarray]:
    """Each row's two ends in the block frame."""
    n = spec.lanes + 1
    widths = _each(spec.lane_width_m, spec.lanes)
    d = np.concatenate([[0.0], np.cumsum(widths)])
    lengths, starts = _each(spec.row_length_m, n), _each(spec.row_start_m, n)
    angles = _each(spec.row_angle_deg, n)
    out = []
    for i in range(n):
        a = math.radians(angles[i])
        # rotate about the row's midpoint so the lanes keep their widths at mid-length
        mid = np.array([starts[i] + lengths[i] / 2.0, d[i]])
        half = np.array([math.cos(a), math.sin(a)]) * lengths[i] / 2.0
        out.append(np.array([mid - half, mid + half]))
    return out


def block_geojson(spec: BlockSpec) -> dict:
    frame = RowFrame((0.0, 0.0), spec.bearing_deg)
    local = LocalFrame(*spec.datum)

    def lonlat(sd: np.ndarray) -> list[list[float]]:
        out = []
        for e, n in frame.to_enu_array(np.asarray(sd, float).reshape(-1, 2)):
            lat, lon, _ = local.to_geodetic(float(e), float(n), 0.0)
            out.append([round(lon, 9), round(lat, 9)])
        return out

    rows = row_lines_sd(spec)
    feats = []
    for i, line in enumerate(rows):
        coords = lonlat(line)
        if i in spec.reverse_rows:
            coords = coords[::-1]
        props = {
            "kind": "row",
            "id": f"R{i + 1}",
            "tree_spacing_m": spec.tree_spacing_m,
            "trunk_radius_m": spec.trunk_radius_m,
            "variety": "example",  # kept and ignored
        }
        if spec.missing.get(i):
            props["missing"] = list(spec.missing[i])
        feats.append(_feature(props, "LineString", coords))
    allpts = np.vstack(rows)
    s_lo, s_hi = allpts[:, 0].min() - spec.headland_m, allpts[:, 0].max() + spec.headland_m
    d_lo, d_hi = allpts[:, 1].min() - spec.side_margin_m, allpts[:, 1].max() + spec.side_margin_m
    ring = [(s_lo, d_lo), (s_hi, d_lo), (s_hi, d_hi), (s_lo, d_hi), (s_lo, d_lo)]
    feats.append(_feature({"kind": "boundary", "name": "block"}, "Polygon", [lonlat(ring)]))
    for k, poly in enumerate(spec.keepouts_sd):
        closed = [*poly, poly[0]]
        feats.append(_feature({"kind": "keepout", "id": f"K{k + 1}"}, "Polygon", [lonlat(closed)]))
    park = lonlat(np.array([[s_lo + 1.0, d_lo + 1.0]]))[0]
    feats.append(_feature({"kind": "park"}, "Point", park))
    props: dict = {"headland_width_m": spec.headland_m}
    if spec.datum_property:
        props["datum"] = [spec.datum[1], spec.datum[0], spec.datum[2]]
    return {"type": "FeatureCollection", "properties": props, "features": feats}


def _feature(props: dict, kind: str, coords) -> dict:
    return {
        "type": "Feature",
        "properties": props,
        "geometry": {"type": kind, "coordinates": coords},
    }

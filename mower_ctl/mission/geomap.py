"""The orchard block's map: one GeoJSON file (RFC 7946) -> features in the local ENU frame.

Every feature says what it is in ``properties.kind``:

- ``row``: a LineString of trunks, properties ``id``, ``tree_spacing_m``, ``trunk_radius_m``
  and optionally ``missing`` (indices of absent trees counted from the first vertex);
- ``boundary``: the block's Polygon, a hard geofence (exactly one);
- ``headland``: a Polygon where the robot may turn (any number);
- ``keepout``: a Polygon the robot never enters (optionally ``id``);
- ``park``: a Point.

The collection's own ``properties`` may hold ``headland_width_m`` (used when no headland
Polygon is drawn) and ``datum`` ([lon, lat] or [lon, lat, h], GeoJSON's order). Without a
datum the local frame is centred on the first vertex of the first row in the file, at
height 0. Other properties are kept (``Feature.properties``) and ignored. Positions are
[lon, lat] in WGS84 (RFC 7946 section 3.1.1); a latitude outside +-90 or a vertex farther
than ``MAX_EXTENT_M`` from the datum is refused as a probable swap of the two.

Whatever the file holds, :func:`load_map` ends in an :class:`OrchardMap` or a ConfigError
whose lines name the file and the feature (its index and its id where it has one).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from shapely import LineString, Polygon
from shapely.validation import explain_validity

from mower_base.params import ConfigError, read_bounded, short
from mower_ctl.geo import LocalFrame

KINDS = ("row", "boundary", "headland", "keepout", "park")
MAX_MAP_BYTES = 8 * 1024 * 1024
MAX_FEATURES = 2000
MAX_VERTICES = 20000  # of one feature
MAX_EXTENT_M = 5000.0  # a vertex this far from the datum is not of the same block
MAX_TREES = 5000  # of one row
TREE_SLACK_M = 0.05


@dataclass(frozen=True, slots=True)
class Feature:
    index: int  # its place in the file's features
    kind: str
    name: str  # for messages: "feature 3 (row 'R2')"
    properties: Mapping[str, Any]


@dataclass(frozen=True, slots=True)
class MapRow:
    """A tree row: its trunk line (ENU, metres) and its trees."""

    feature: Feature
    id: str
    line_enu_m: np.ndarray  # (N, 2) vertices in the file's order
    tree_spacing_m: float
    trunk_radius_m: float
    missing: tuple[int, ...]

    @property
    def trees_enu_m(self) -> np.ndarray:
        """(K, 2) the trunks present: every tree_spacing_m along the line from its first
        vertex, the missing ones left out."""
        line = LineString(self.line_enu_m)
        keep = [i for i in range(self.tree_count) if i not in set(self.missing)]
        pts = [line.interpolate(i * self.tree_spacing_m) for i in keep]
        return np.array([(p.x, p.y) for p in pts], float).reshape(-1, 2)

    @property
    def tree_count(self) -> int:
        """Trees from the first vertex every tree_spacing_m (a last one within TREE_SLACK_M
        short of the line's end counts: a drawn line is not exact to the millimetre)."""
        length = LineString(self.line_enu_m).length
        return int(math.floor((length + TREE_SLACK_M) / self.tree_spacing_m)) + 1


@dataclass(frozen=True, slots=True)
class Area:
    feature: Feature
    polygon: Polygon  # ENU, metres


@dataclass(frozen=True, slots=True)
class OrchardMap:
    source: str
    datum: tuple[float, float, float]  # lat_deg, lon_deg, h_m
    datum_from: str  # "properties.datum" or "first row vertex"
    rows: tuple[MapRow, ...]
    boundary: Area
    headlands: tuple[Area, ...]
    keepouts: tuple[Area, ...]
    park_enu_m: tuple[float, float] | None
    headland_width_m: float | None
    properties: Mapping[str, Any] = field(default_factory=dict)
    digest: str = ""  # sha256 of the file's bytes
    text: str = ""  # the file as read (UTF-8): a recording carries it for its replay

    @property
    def frame(self) -> LocalFrame:
        return LocalFrame(*self.datum)


class _Problems:
    def __init__(self, source: str):
        self.source = source
        self.lines: list[str] = []

    def add(self, where: str, what: str) -> None:
        self.lines.append(f"{self.source}: {where}: {what}")

    def raise_if_any(self) -> None:
        if self.lines:
            raise ConfigError(self.lines)


def load_map(path: str | Path) -> OrchardMap:
    """Read and check a map file (at most MAX_MAP_BYTES of UTF-8 JSON)."""
    raw = read_bounded(path, MAX_MAP_BYTES, "a map")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{path}: not GeoJSON (UTF-8 JSON): {exc}"]) from None
    return map_from_text(text, str(path))


def map_from_text(text: str, source: str) -> OrchardMap:
    """A map from its file's text (a recording's copy), with the digest that file had."""
    import hashlib

    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError([f"{source}: not GeoJSON (UTF-8 JSON): {exc}"]) from None
    m = map_from_geojson(data, source)
    object.__setattr__(m, "digest", hashlib.sha256(text.encode("utf-8")).hexdigest())
    object.__setattr__(m, "text", text)
    return m


def map_from_geojson(data: Any, source: str = "<map>") -> OrchardMap:
    """Check a parsed GeoJSON FeatureCollection and project it to the local frame."""
    pr = _Problems(source)
    if not isinstance(data, Mapping) or data.get("type") != "FeatureCollection":
        raise ConfigError([f"{source}: must be a GeoJSON FeatureCollection (got {short(data)})"])
    feats = data.get("features")
    if not isinstance(feats, list) or not feats:
        raise ConfigError([f"{source}: features: must be a non-empty list"])
    if len(feats) > MAX_FEATURES:
        raise ConfigError([f"{source}: features: at most {MAX_FEATURES} (got {len(feats)})"])
    props = data.get("properties") or {}
    if not isinstance(props, Mapping):
        raise ConfigError([f"{source}: properties: must be an object (got {short(props)})"])
    parsed = [_feature(i, f, pr) for i, f in enumerate(feats)]
    pr.raise_if_any()
    good = [p for p in parsed if p is not None]
    rows_ll = [(f, c) for f, c in good if f.kind == "row"]
    datum, datum_from = _datum(props, rows_ll, pr)
    headland_width = _headland_width(props, pr)
    pr.raise_if_any()
    frame = LocalFrame(*datum)

    def enu(f: Feature, coords: list) -> np.ndarray:
        out = np.array([frame.to_enu(lat, lon, datum[2])[:2] for lon, lat in coords], float)
        far = np.hypot(out[:, 0], out[:, 1]).max()
        if far > MAX_EXTENT_M:
            pr.add(
                f.name,
                f"lies {far / 1000:.1f} km from the datum (at most {MAX_EXTENT_M / 1000:g} km): "
                "are lat and lon swapped? GeoJSON positions are [lon, lat]",
            )
        return out

    rows: list[MapRow] = []
    boundary: list[Area] = []
    headlands: list[Area] = []
    keepouts: list[Area] = []
    parks: list[tuple[float, float]] = []
    for f, coords in good:
        if f.kind == "row":
            row = _row(f, enu(f, coords), pr)
            if row is not None:
                rows.append(row)
        elif f.kind == "park":
            xy = enu(f, [coords])[0]
            parks.append((float(xy[0]), float(xy[1])))
        else:
            poly = _polygon(f, [enu(f, ring) for ring in coords], pr)
            if poly is not None:
                {"boundary": boundary, "headland": headlands, "keepout": keepouts}[f.kind].append(
                    Area(f, poly)
                )
    drawn = sum(f.kind == "boundary" for f, _ in good)
    if drawn != 1:
        pr.add("features", f"must hold exactly one boundary Polygon (got {drawn})")
    if len(rows) < 2:
        pr.add("features", f"must hold at least two rows to make a lane (got {len(rows)})")
    if len(parks) > 1:
        pr.add("features", f"at most one park Point (got {len(parks)})")
    pr.raise_if_any()
    _check_layout(rows, boundary[0], keepouts, pr)
    pr.raise_if_any()
    return OrchardMap(
        source=source,
        datum=datum,
        datum_from=datum_from,
        rows=tuple(rows),
        boundary=boundary[0],
        headlands=tuple(headlands),
        keepouts=tuple(keepouts),
        park_enu_m=parks[0] if parks else None,
        headland_width_m=headland_width,
        properties=dict(props),
    )


# ---------------------------------------------------------------- features

_GEOMETRY = {
    "row": "LineString",
    "boundary": "Polygon",
    "headland": "Polygon",
    "keepout": "Polygon",
    "park": "Point",
}


def _feature(i: int, f: Any, pr: _Problems) -> tuple[Feature, Any] | None:
    where = f"feature {i}"
    if not isinstance(f, Mapping) or f.get("type") != "Feature":
        pr.add(where, f"must be a GeoJSON Feature (got {short(f)})")
        return None
    props = f.get("properties")
    if not isinstance(props, Mapping):
        pr.add(where, "properties: must be an object with a kind")
        return None
    kind = props.get("kind")
    ident = props.get("id")
    name = f"{where} ({kind} {str(ident)!r})" if ident is not None else f"{where} ({kind})"
    if kind not in KINDS:
        pr.add(where, f"properties.kind: must be one of {', '.join(KINDS)} (got {short(kind)})")
        return None
    feat = Feature(i, str(kind), name, dict(props))
    geom = f.get("geometry")
    want = _GEOMETRY[kind]
    if not isinstance(geom, Mapping) or geom.get("type") != want:
        got = geom.get("type") if isinstance(geom, Mapping) else geom
        pr.add(name, f"geometry: a {kind} must be a {want} (got {short(got)})")
        return None
    coords = geom.get("coordinates")
    depth = {"Point": 0, "LineString": 1, "Polygon": 2}[want]
    problem = _check_positions(coords, depth)
    if problem:
        pr.add(name, f"geometry.coordinates: {problem}")
        return None
    return feat, _strip_height(coords, depth)


def _check_positions(c: Any, depth: int, count: list[int] | None = None) -> str | None:
    """None when ``c`` nests ``depth`` lists of [lon, lat(, h)] positions within range."""
    count = count if count is not None else [0]
    if depth == 0:
        ok = (
            isinstance(c, list)
            and len(c) in (2, 3)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in c)
            and all(math.isfinite(v) for v in c)
        )
        if not ok:
            return f"a position must be [lon, lat] or [lon, lat, h] numbers (got {short(c)})"
        count[0] += 1
        if count[0] > MAX_VERTICES:
            return f"at most {MAX_VERTICES} positions in one feature"
        lon, lat = c[0], c[1]
        if not -90.0 <= lat <= 90.0 and -90.0 <= lon <= 90.0:
            return (
                f"latitude {lat} is out of range but longitude {lon} would be a latitude: "
                "lat and lon swapped? GeoJSON positions are [lon, lat]"
            )
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            return f"[lon, lat] must be within [-180..180, -90..90] (got {short(c)})"
        return None
    if not isinstance(c, list) or not c:
        return f"must be a non-empty list (got {short(c)})"
    for item in c:
        problem = _check_positions(item, depth - 1, count)
        if problem:
            return problem
    return None


def _strip_height(c: Any, depth: int) -> Any:
    if depth == 0:
        return (float(c[0]), float(c[1]))
    return [_strip_height(x, depth - 1) for x in c]


def _number(props: Mapping, key: str, name: str, pr: _Problems, lo: float, hi: float) -> float:
    v = props.get(key)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and lo < v <= hi
    if not ok:
        pr.add(name, f"properties.{key}: must be a number > {lo:g} and <= {hi:g} (got {short(v)})")
        return math.nan
    return float(v)


def _row(f: Feature, xy: np.ndarray, pr: _Problems) -> MapRow | None:
    n0 = len(pr.lines)
    ident = f.properties.get("id")
    if not isinstance(ident, (str, int)) or isinstance(ident, bool) or str(ident) == "":
        pr.add(
            f.name, f"properties.id: a row needs an id, a string or integer (got {short(ident)})"
        )
    spacing = _number(f.properties, "tree_spacing_m", f.name, pr, 0.2, 50.0)
    radius = _number(f.properties, "trunk_radius_m", f.name, pr, 0.0, 2.0)
    missing = f.properties.get("missing", [])
    if not (
        isinstance(missing, list)
        and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in missing)
    ):
        pr.add(
            f.name,
            f"properties.missing: must be a list of tree indices >= 0 (got {short(missing)})",
        )
        missing = []
    line = LineString(xy)
    if len(xy) < 2 or line.length < 1.0:
        pr.add(f.name, f"a row must be at least 1 m long (got {line.length:.2f} m)")
    elif not line.is_simple:
        pr.add(f.name, "the row's line crosses itself")
    if len(pr.lines) > n0:
        return None
    row = MapRow(f, str(ident), xy, spacing, radius, tuple(sorted(set(missing))))
    if row.tree_count > MAX_TREES:
        pr.add(f.name, f"at most {MAX_TREES} trees in a row (got {row.tree_count})")
        return None
    beyond = [k for k in row.missing if k >= row.tree_count]
    if beyond:
        pr.add(
            f.name,
            f"properties.missing: the row has trees 0..{row.tree_count - 1} (got {beyond})",
        )
        return None
    return row


def _polygon(f: Feature, rings: list[np.ndarray], pr: _Problems) -> Polygon | None:
    if any(len(r) < 4 for r in rings):
        pr.add(f.name, "a Polygon's ring needs at least 4 positions (closed)")
        return None
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        why = explain_validity(poly)
        what = "self-intersecting" if "intersection" in why.lower() else "invalid"
        pr.add(f.name, f"{what} polygon: {why} (local metres from the datum)")
        return None
    if poly.area <= 0:
        pr.add(f.name, "the polygon has no area")
        return None
    return poly


def _datum(props: Mapping, rows: list, pr: _Problems) -> tuple[tuple[float, float, float], str]:
    d = props.get("datum")
    if d is not None:
        if _check_positions(d, 0) is not None:
            pr.add("properties.datum", f"must be [lon, lat] or [lon, lat, h] (got {short(d)})")
            return (0.0, 0.0, 0.0), ""
        h = float(d[2]) if len(d) == 3 else 0.0
        return (float(d[1]), float(d[0]), h), "properties.datum"
    if not rows:
        return (0.0, 0.0, 0.0), ""
    lon, lat = rows[0][1][0]
    return (lat, lon, 0.0), "first row vertex"


def _headland_width(props: Mapping, pr: _Problems) -> float | None:
    if "headland_width_m" not in props:
        return None
    return _number(props, "headland_width_m", "properties", pr, 0.0, 100.0)


def _check_layout(rows: list[MapRow], boundary: Area, keepouts: list[Area], pr: _Problems) -> None:
    """Rows inside the boundary, no two rows crossing, unique ids, keep-outs inside."""
    fence = boundary.polygon
    lines = [LineString(r.line_enu_m) for r in rows]
    seen: dict[str, MapRow] = {}
    for r, line in zip(rows, lines, strict=True):
        if r.id in seen:
            pr.add(r.feature.name, f"row id {r.id!r} is also {seen[r.id].feature.name}'s")
        seen[r.id] = r
        if not fence.contains(line):
            outside = line.difference(fence).length
            pr.add(
                r.feature.name,
                f"lies outside the boundary ({boundary.feature.name}) for {outside:.2f} m",
            )
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            if lines[i].intersects(lines[j]):
                p = lines[i].intersection(lines[j]).representative_point()
                pr.add(
                    rows[i].feature.name,
                    f"crosses {rows[j].feature.name} near ({p.x:.1f}, {p.y:.1f}) m from the datum",
                )
    for k in keepouts:
        if not fence.intersects(k.polygon):
            pr.add(k.feature.name, "the keep-out lies outside the boundary")

"""What the operator's page draws, beyond the state (pure): the site and the mowed track.

Two retained payloads (docs/operator.md, "The operator's page"), both in the site's local ENU
frame (metres east and north of ``datum``, the frame of the state's ``pose.x_m``/``y_m``):

    map       the block once: its boundary, headlands and keep-outs, the tree rows with their
              trees, the lanes, the planned passes (and the lane each belongs to) and turns,
              the robot's outline and the cut width. A one-lane mission has no map file: its
              two tree rows and its passes come from the site and the mission sections.
    coverage  the fused track while the blade was commanded on, as polylines a point every
              ``COVERAGE_STEP_M``; the page strokes them at the cut width.

:class:`CoverageTrack` grows in the loop's thread (an append per ``COVERAGE_STEP_M`` driven,
nothing else) and is read by the link's publisher thread up to a count taken in the loop:
append-only lists, so the reader never sees a half-made point.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from mower_base.robot import Outline
from mower_ctl.geo import RowFrame

COVERAGE_STEP_M = 0.25  # a track point every this many metres
MAX_POINTS = 200_000  # the track kept at most: 50 km mowed
MAP_DIGITS = 2  # centimetres


def _xy(points: Iterable[Sequence[float]] | np.ndarray) -> list[list[float]]:
    """(N, 2) points as lists of floats to the centimetre (vectorized: the state's path and
    obstacles pass here at 5 Hz in the loop's thread)."""
    a = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.round(a, MAP_DIGITS).tolist()


def _ring(polygon) -> list[list[float]]:
    """A shapely Polygon's outer ring, without the repeated closing vertex."""
    return _xy(list(polygon.exterior.coords)[:-1])


def _base(robot_id: str, datum: Sequence[float], outline: Outline, cut_width_m: float) -> dict:
    lat, lon, h = datum
    return {
        "robot_id": robot_id,
        "frame": "enu",
        "datum": {"lat_deg": float(lat), "lon_deg": float(lon), "h_m": float(h)},
        "outline": {
            "front_m": outline.front_m,
            "rear_m": outline.rear_m,
            "half_width_m": outline.half_width_m,
        },
        "cut_width_m": cut_width_m,
    }


def block_map(robot_id: str, plan, outline: Outline, cut_width_m: float) -> dict:
    """The ``map`` payload of a block (a mission.plan.MissionPlan)."""
    m = plan.map
    lane_no = {lane.id: i for i, lane in enumerate(plan.lanes)}
    return _base(robot_id, m.datum, outline, cut_width_m) | {
        "source": m.source.rsplit("/", 1)[-1],
        "boundary": _ring(m.boundary.polygon),
        "headlands": [_ring(a.polygon) for a in m.headlands],
        "keepouts": [_ring(a.polygon) for a in m.keepouts],
        "rows": [
            {"id": r.id, "line": _xy(r.line_enu_m), "trees": _xy(r.trees_enu_m)} for r in m.rows
        ],
        "lanes": [{"id": lane.id, "polygon": _ring(lane.polygon())} for lane in plan.lanes],
        "passes": [
            {
                "lane": p.lane.id,
                "lane_index": lane_no[p.lane.id],
                "start": _xy([p.frame.to_enu(*p.start_sd)])[0],
                "end": _xy([p.frame.to_enu(*p.end_sd)])[0],
            }
            for p in plan.passes
        ],
        "turns": [_xy(t.poses[:, :2]) for t in plan.turns],
    }


def lane_map(
    robot_id: str,
    datum: Sequence[float],
    rows: RowFrame,
    row_length_m: float,
    row_width_m: float,
    tree_spacing_m: float,
    passes: Sequence[tuple[tuple[float, float], tuple[float, float]]],
    outline: Outline,
    cut_width_m: float,
) -> dict:
    """The ``map`` payload of a one-lane mission: the lane's two tree rows at d = +-width/2
    over s in [0, row_length_m], a tree every ``tree_spacing_m``, and its passes (start and
    end in the row frame)."""
    n = int(math.floor(row_length_m / tree_spacing_m + 1e-9)) + 1
    s = np.arange(n) * tree_spacing_m
    half = row_width_m / 2.0
    sides = (("right", -half), ("left", half))
    lane = [(0.0, -half), (row_length_m, -half), (row_length_m, half), (0.0, half)]
    return _base(robot_id, datum, outline, cut_width_m) | {
        "source": "site",
        "boundary": None,
        "headlands": [],
        "keepouts": [],
        "rows": [
            {
                "id": name,
                "line": _xy([rows.to_enu(0.0, d), rows.to_enu(row_length_m, d)]),
                "trees": _xy(rows.to_enu_array(np.column_stack((s, np.full(n, d))))),
            }
            for name, d in sides
        ],
        "lanes": [{"id": "lane", "polygon": _xy(rows.to_enu_array(np.array(lane)))}],
        "passes": [
            {
                "lane": "lane",
                "lane_index": 0,
                "start": _xy([rows.to_enu(*a)])[0],
                "end": _xy([rows.to_enu(*b)])[0],
            }
            for a, b in passes
        ],
        "turns": [],
    }


class CoverageTrack:
    """The fused track while the blade is on: polylines of points ``step_m`` apart, at most
    ``max_points`` (then further points are counted, not kept). ``add`` (loop thread)
    appends each point already encoded as JSON text, so that ``payload_json(count)`` (the
    publisher's thread) only joins strings: 3 ms for 50 000 points (12 km mowed) where
    json.dumps of the same numbers took 41 ms on the 2-core development machine, time the
    loop's thread would wait for the interpreter's lock."""

    def __init__(
        self, cut_width_m: float, step_m: float = COVERAGE_STEP_M, max_points: int = MAX_POINTS
    ):
        self.cut_width_m = cut_width_m
        self.step_m = step_m
        self.max_points = max_points
        # the points as JSON text, and the index where each polyline begins: one tuple,
        # swapped whole by clear() (a reader keeps the pair it took)
        self.lists: tuple[list[str], list[int]] = ([], [])
        self.dropped = 0  # points beyond max_points
        self._last: tuple[float, float] | None = None  # the end of the polyline growing

    @property
    def count(self) -> int:
        return len(self.lists[0])

    def add(self, x_m: float, y_m: float, blade_on: bool) -> bool:
        """One pose; True when a point was added."""
        if not blade_on or not (math.isfinite(x_m) and math.isfinite(y_m)):
            self._last = None  # the blade stopped: the polyline ends
            return False
        p = (round(x_m, MAP_DIGITS), round(y_m, MAP_DIGITS))
        last = self._last
        if last is not None and math.hypot(p[0] - last[0], p[1] - last[1]) < self.step_m:
            return False
        texts, starts = self.lists
        if len(texts) >= self.max_points:
            self.dropped += 1
            return False
        if last is None:
            starts.append(len(texts))
        texts.append(f"[{p[0]!r},{p[1]!r}]")
        self._last = p
        return True

    def clear(self) -> None:
        """A new mission: a new track."""
        self.lists, self._last, self.dropped = ([], []), None, 0

    def payload_json(self, count: int, t_s: float) -> str:
        """The ``coverage`` payload of the first ``count`` points, as JSON text."""
        texts, starts = self.lists
        count = min(count, len(texts))
        bounds = [i for i in starts if i < count] + [count]
        tracks = ",".join(
            "[" + ",".join(texts[a:b]) + "]" for a, b in zip(bounds, bounds[1:], strict=False)
        )
        return (
            f'{{"t_s": {round(t_s, 3)!r}, "cut_width_m": {self.cut_width_m!r}, '
            f'"points": {count}, "dropped": {self.dropped}, "tracks": [{tracks}]}}'
        )


def to_enu_points(rows: RowFrame, sd: np.ndarray | None, most: int) -> list[list[float]]:
    """Row-frame points to ENU, at most ``most`` of them evenly taken (the last kept)."""
    if sd is None or len(sd) == 0:
        return []
    sd = np.asarray(sd, dtype=float)[:, :2]
    n = len(sd)
    if n > most:  # evenly, the first and the last kept
        sd = sd[[(i * (n - 1) + (most - 1) // 2) // (most - 1) for i in range(most)]]
    xy = rows.to_enu_array(sd)
    return _xy(xy[np.isfinite(xy).all(axis=1)])

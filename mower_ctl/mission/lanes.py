"""Lanes from adjacent tree rows: each with its own row frame, width and length.

The rows are ordered across the block (by the lateral offset of their midpoints, right to
left of the block's mean row direction) and each adjacent pair makes a lane. A row is taken
as the chord from its first to its last vertex, oriented along the block's direction (a row
drawn the other way round is read backwards; its trees still count from its first vertex).

A lane's frame (``geo.RowFrame``): +s along the bisector of its two rows, s = 0 where the
first of the two rows starts, s = ``length_m`` where the last one ends; d = 0 midway between
the rows at mid-length. Rows a few degrees off parallel make ``d_right``/``d_left`` vary
along s; ``width_m`` is the narrowest distance between them along the lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely import Polygon

from mower_base.params import ConfigError
from mower_ctl.geo import RowFrame
from mower_ctl.mission.geomap import MapRow, OrchardMap

MIN_LANE_WIDTH_M = 1.5  # the narrowest lane a scenario allows (mower_base.scenario.Row)
MAX_ROW_ANGLE_DEG = 15.0  # a row this far off the block's direction is not of the block


@dataclass(frozen=True, slots=True)
class Lane:
    index: int  # 0 = the rightmost lane of the block
    id: str  # "<right row id>-<left row id>"
    right: MapRow
    left: MapRow
    frame: RowFrame  # the lane's row frame (+s along the lane)
    length_m: float
    # the trunk lines in the lane frame: d = d0 + (d1 - d0) * s / length at s
    d_right_m: tuple[float, float]  # at s = 0 and s = length
    d_left_m: tuple[float, float]

    @property
    def width_m(self) -> float:
        """The narrowest distance between the trunk lines."""
        return min(self.d_left_m[0] - self.d_right_m[0], self.d_left_m[1] - self.d_right_m[1])

    def d_at(self, side: str, s_m: float) -> float:
        d0, d1 = self.d_right_m if side == "right" else self.d_left_m
        return d0 + (d1 - d0) * s_m / self.length_m

    def polygon(self) -> Polygon:
        """The lane between its trunk lines over s in [0, length] (ENU)."""
        return self.band_polygon(0.0)

    def band_polygon(self, clearance_m: float) -> Polygon:
        """The lane less ``clearance_m`` from each trunk line, over s in [0, length] (ENU)."""
        L, c = self.length_m, clearance_m
        (r0, r1), (l0, l1) = self.d_right_m, self.d_left_m
        sd = [(0.0, r0 + c), (L, r1 + c), (L, l1 - c), (0.0, l0 - c)]
        return Polygon(self.frame.to_enu_array(np.array(sd)))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / float(np.hypot(v[0], v[1]))


def _bearing_deg(u: np.ndarray) -> float:
    return math.degrees(math.atan2(u[0], u[1])) % 360.0


def row_chords(m: OrchardMap) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The block's mean row direction and each row's (start, end) oriented along it."""
    first = m.rows[0].line_enu_m
    u0 = _unit(first[-1] - first[0])
    chords = []
    total = np.zeros(2)
    for r in m.rows:
        a, b = r.line_enu_m[0], r.line_enu_m[-1]
        if float(np.dot(b - a, u0)) < 0:
            a, b = b, a
        chords.append((a, b))
        total += _unit(b - a)
    return _unit(total), chords


def derive_lanes(m: OrchardMap) -> tuple[Lane, ...]:
    """The lanes of the block, right to left; ConfigError naming the rows that cannot make
    one (a row off the block's direction, two rows too close)."""
    u, chords = row_chords(m)
    n = np.array([-u[1], u[0]])  # left of +s
    problems = []
    for r, (a, b) in zip(m.rows, chords, strict=True):
        off = math.degrees(math.acos(min(1.0, float(np.dot(_unit(b - a), u)))))
        if off > MAX_ROW_ANGLE_DEG:
            problems.append(
                f"{m.source}: {r.feature.name}: runs {off:.1f} deg off the block's rows "
                f"(at most {MAX_ROW_ANGLE_DEG:g})"
            )
    offsets = [float(np.dot((a + b) / 2.0, n)) for a, b in chords]
    order = sorted(range(len(m.rows)), key=lambda i: offsets[i])
    lanes = []
    for k in range(len(order) - 1):
        i, j = order[k], order[k + 1]
        lane = _lane(k, m.rows[i], chords[i], m.rows[j], chords[j])
        if lane.width_m < MIN_LANE_WIDTH_M:
            problems.append(
                f"{m.source}: {m.rows[i].feature.name} and {m.rows[j].feature.name}: "
                f"{lane.width_m:.2f} m apart, a lane needs at least {MIN_LANE_WIDTH_M} m"
            )
        lanes.append(lane)
    if problems:
        raise ConfigError(problems)
    return tuple(lanes)


def _lane(k: int, right: MapRow, rc, left: MapRow, lc) -> Lane:
    u = _unit(_unit(rc[1] - rc[0]) + _unit(lc[1] - lc[0]))
    bearing = _bearing_deg(u)
    o = (rc[0] + lc[0]) / 2.0
    probe = RowFrame((float(o[0]), float(o[1])), bearing)
    ends = probe.to_row_array(np.array([rc[0], rc[1], lc[0], lc[1]]))
    s0 = float(min(ends[0, 0], ends[2, 0]))
    s1 = float(max(ends[1, 0], ends[3, 0]))
    length = s1 - s0

    def d_line(p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
        slope = (q[1] - p[1]) / (q[0] - p[0])
        return p[1] + slope * (s0 - p[0]), p[1] + slope * (s1 - p[0])

    dr, dl = d_line(ends[0], ends[1]), d_line(ends[2], ends[3])
    mid = ((dr[0] + dr[1]) / 2.0 + (dl[0] + dl[1]) / 2.0) / 2.0
    origin = probe.to_enu(s0, mid)
    return Lane(
        index=k,
        id=f"{right.id}-{left.id}",
        right=right,
        left=left,
        frame=RowFrame((float(origin[0]), float(origin[1])), bearing),
        length_m=length,
        d_right_m=(dr[0] - mid, dr[1] - mid),
        d_left_m=(dl[0] - mid, dl[1] - mid),
    )

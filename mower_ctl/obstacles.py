"""Obstacle memory: detections of successive scans merged into a short-lived map.

A thin obstacle far away is hit by only a few beams and drops in and out of single scans;
a planner fed scan by scan would see the world flicker and switch sides around obstacles.
Detections within ``match_m`` of a remembered obstacle refresh it (position smoothed,
the radius the largest seen); an obstacle not seen for ``memory_s`` is forgotten (a person
who walked away).

Not being seen is not being gone. The LiDAR's lowest beam meets the ground some metres out
(3.4 m for a VLP-16 at 0.9 m): as the robot closes in on a low obstacle, the beams pass over
it and it drops out of every scan while it is still there, right in front of the wheels.
So an obstacle within ``hold_range_m`` of the robot is forgotten only once its place has been
seen free since it was last seen: ``free_min_points`` ground returns inside it (a beam reached
the ground where it stood), or, for what was never taken for a person, ``free_min_rays``
returns beyond it on rays that crossed its place lower than the tallest it was seen, by
``free_view_margin_m`` (the sensor would have seen it there: a tall post taken away). Not a
person: one who lies down there is below every beam that crosses the place, and stays
remembered; one who walks away is followed out by the detections. Farther
out, time alone forgets it, as before; the robot comes back in range of anything it left
there and sees it again.
A view in part does not move what was seen whole. Within ``config.lidar.seen_whole_from_m``
of the sensor a short obstacle shows only the far side of its top (the lowest ring passes
over its near face), so the centre of each such view lies farther from the robot than the
obstacle: smoothed in, it walked the remembered disc 0.27-0.34 m away from the real one on
campaign orchards, and the stop zone and the planner went by the disc into the obstacle. So
once an obstacle has been seen whole, a view in part (``partial``) refreshes it (seen, its
radius and height the largest) and moves it only sideways or towards the robot (a thing
pushed, the pose's own drift), never away; its first whole view places it; one never seen
whole is smoothed as before, and a person is followed wherever seen. Such a view's centre
lies up to the obstacle's radius beyond its own, away from the robot, so it refreshes what
was seen whole up to that radius and ``match_m`` more in that direction (``match_m`` across
it, as every view): at ``match_m`` alone one split view (orchard 14) became a second
obstacle that the later views walked away, while the one seen whole, no longer refreshed,
was held where it stood. Not for people, neither the view nor the item: a person is
followed, and would take an obstacle's place with them.
Pure: row-frame arrays in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_ctl.config.lidar import ObstacleMemoryConfig


@dataclass
class _Remembered:
    s_m: float
    d_m: float
    radius_m: float
    last_seen_s: float
    hits: int = 1
    person: bool = False  # once it could be a person, it stays one while remembered
    height_m: float = 0.0  # the tallest it was seen above the ground (0: not known)
    seen_free: bool = False  # its place was seen free since it was last seen
    whole: bool = False  # seen whole at least once (placed by those views)


def _robot_distance(rs: float, rd: float) -> float | None:
    """The length of (rs, rd), the robot-to-obstacle offset; None where it gives no
    direction (a NaN robot place, or the robot on the obstacle's centre)."""
    n = math.hypot(rs, rd)
    return n if math.isfinite(n) and n > 0.0 else None


def _not_away(ds: float, dd: float, rs: float, rd: float) -> tuple[float, float]:
    """The move (ds, dd) less any part of it away from the robot (the obstacle lies along
    (rs, rd) from the robot): a view in part errs away from the robot, not sideways."""
    n = _robot_distance(rs, rd)
    if n is None:  # no direction: not at all
        return 0.0, 0.0
    away = (ds * rs + dd * rd) / n
    if away <= 0.0:
        return ds, dd
    return ds - away * rs / n, dd - away * rd / n


class ObstacleMemory:
    def __init__(self, cfg: ObstacleMemoryConfig | None = None):
        cfg = ObstacleMemoryConfig() if cfg is None else cfg
        self.cfg = cfg
        self.items: list[_Remembered] = []

    def update(
        self,
        sd: np.ndarray,
        radii: np.ndarray,
        now_s: float,
        persons: np.ndarray | None = None,
        *,
        heights: np.ndarray | None = None,
        free: np.ndarray | None = None,
        robot_sd: tuple[float, float] | None = None,
        partial: np.ndarray | None = None,
    ) -> None:
        """Merge one scan's detections (row frame) taken at ``now_s``; ``persons`` marks
        those that could be a person. ``free`` (one per item remembered before this scan, in
        the order of :meth:`arrays`): this scan saw the item's place free. ``robot_sd``: where
        the robot is (row frame); without it nothing is held and time alone forgets.
        ``heights``: each detection's height above the ground (kept as the tallest seen).
        ``partial``: each detection was seen in part (too near to be seen whole: the module's
        docstring); without it every view counts as whole."""
        if free is not None:
            for it, f in zip(self.items, np.asarray(free, dtype=bool).reshape(-1), strict=True):
                it.seen_free |= bool(f)
        a = self.cfg.alpha
        radii = np.asarray(radii).reshape(-1)
        flags = np.zeros(len(radii), dtype=bool) if persons is None else np.asarray(persons)
        tops = np.zeros(len(radii)) if heights is None else np.asarray(heights).reshape(-1)
        parts = np.zeros(len(radii), dtype=bool) if partial is None else np.asarray(partial)
        for (s, d), r, person, top, part in zip(
            np.asarray(sd).reshape(-1, 2), radii, flags.reshape(-1), tops, parts.reshape(-1),
            strict=True,
        ):  # fmt: skip
            best, best_dist = None, math.inf
            beyond = part and not person and robot_sd is not None
            for it in self.items:
                ds, dd = s - it.s_m, d - it.d_m
                dist = math.hypot(ds, dd)
                if dist > best_dist:
                    continue
                if dist <= self.cfg.match_m or (
                    beyond and it.whole and not it.person and self._beyond(it, ds, dd, robot_sd)
                ):
                    best, best_dist = it, dist
            if best is None:
                self.items.append(
                    _Remembered(
                        float(s), float(d), float(r), now_s, 1, bool(person), float(top),
                        whole=not part,
                    )
                )  # fmt: skip
            else:
                # a person is followed where they are seen (a walking one would leave its
                # smoothed place behind, held near the robot as if still there); a thin
                # obstacle that flickers in and out of scans is smoothed; a view in part of
                # what was seen whole leaves its place
                ds, dd = s - best.s_m, d - best.d_m
                follow = 1.0 if (person or best.person) else a
                if follow < 1.0 and not part and not best.whole:
                    follow = 1.0  # its first whole view: the views in part before were biased
                elif follow < 1.0 and part and best.whole:  # not away (no robot: not at all)
                    ds, dd = (
                        (0.0, 0.0)
                        if robot_sd is None
                        else _not_away(ds, dd, best.s_m - robot_sd[0], best.d_m - robot_sd[1])
                    )
                best.whole |= not part
                best.person |= bool(person)
                best.s_m += follow * ds
                best.d_m += follow * dd
                # never shrinks: a partial view (the lowest beam grazing the top of a low
                # obstacle as the robot closes in, one side hidden) is no smaller obstacle
                best.radius_m = max(best.radius_m, float(r))
                best.height_m = max(best.height_m, float(top))
                best.last_seen_s = now_s
                best.hits += 1
                best.seen_free = False
        self.items = [it for it in self.items if self._keeps(it, now_s, robot_sd)]

    def _beyond(
        self, it: _Remembered, ds: float, dd: float, robot_sd: tuple[float, float]
    ) -> bool:
        """A view (``ds``, ``dd`` from ``it``) where a view in part of ``it`` lies: beyond it
        from the robot by up to its radius and ``match_m``, within ``match_m`` across."""
        rs, rd = it.s_m - robot_sd[0], it.d_m - robot_sd[1]
        n = _robot_distance(rs, rd)
        if n is None:  # no direction: a view in part is matched within match_m alone
            return False
        along, across = (ds * rs + dd * rd) / n, abs(ds * rd - dd * rs) / n
        m = self.cfg.match_m
        return 0.0 <= along <= it.radius_m + m and across <= m

    def _keeps(self, it: _Remembered, now_s: float, robot_sd: tuple[float, float] | None) -> bool:
        if now_s - it.last_seen_s <= self.cfg.memory_s:
            return True
        if it.seen_free or robot_sd is None:
            return False
        return float(np.hypot(it.s_m - robot_sd[0], it.d_m - robot_sd[1])) <= self.cfg.hold_range_m

    def unseen(self, now_s: float) -> np.ndarray:
        """(M,) bool, in the order of :meth:`arrays`: not seen in the scan taken at ``now_s``."""
        return np.array([it.last_seen_s < now_s for it in self.items], dtype=bool)

    def held(self, now_s: float) -> int:
        """Obstacles kept past ``memory_s`` because their place was not seen free."""
        return sum(now_s - it.last_seen_s > self.cfg.memory_s for it in self.items)

    def shift(self, ds_m: float, dd_m: float) -> None:
        """Move everything remembered: the pose it was mapped with jumped by (ds, dd)."""
        for it in self.items:
            it.s_m += ds_m
            it.d_m += dd_m

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 2) centres and (M,) radii of what is remembered."""
        if not self.items:
            return np.zeros((0, 2)), np.zeros(0)
        return (
            np.array([(it.s_m, it.d_m) for it in self.items]),
            np.array([it.radius_m for it in self.items]),
        )

    def heights(self) -> np.ndarray:
        """(M,) the tallest each was seen, in the order of :meth:`arrays`."""
        return np.array([it.height_m for it in self.items], dtype=float)

    def ever_persons(self) -> np.ndarray:
        """(M,) bool, in the order of :meth:`arrays`: could once have been a person."""
        return np.array([it.person for it in self.items], dtype=bool)

    def last_seen(self) -> np.ndarray:
        """(M,) when each was last seen, in the order of :meth:`arrays`."""
        return np.array([it.last_seen_s for it in self.items], dtype=float)

    def persons(self, now_s: float, seen_within_s: float) -> np.ndarray:
        """(M,) bool, in the order of :meth:`arrays`: could be a person and seen within
        ``seen_within_s`` (a person is seen in every scan; one who walked away is gone
        sooner than a thin obstacle that drops out of single scans)."""
        return np.array(
            [it.person and now_s - it.last_seen_s <= seen_within_s for it in self.items],
            dtype=bool,
        )


def rays_crossing(
    points_xy: np.ndarray,
    heights_m: np.ndarray,
    sensor_xy: tuple[float, float],
    sensor_height_m: float,
    centre_xy: tuple[float, float],
    radius_m: float,
    floor_m: float,
    ceiling_m: float,
) -> int:
    """How many returns (``points_xy``, ``heights_m`` above the ground) lie beyond the disc
    (``centre_xy``, ``radius_m``) on rays from the sensor that crossed it between
    ``floor_m`` and ``ceiling_m`` above the ground: beams that went through the place and
    met nothing there. Heights along a ray are linear in its horizontal distance."""
    v = np.asarray(points_xy, dtype=float) - np.asarray(sensor_xy, dtype=float)
    rho = np.hypot(v[:, 0], v[:, 1])
    cx, cy = centre_xy[0] - sensor_xy[0], centre_xy[1] - sensor_xy[1]
    ok = rho > math.hypot(cx, cy) + radius_m
    if not ok.any():
        return 0
    v, rho, h = v[ok], rho[ok], np.asarray(heights_m, dtype=float)[ok]
    along = (v[:, 0] * cx + v[:, 1] * cy) / rho  # where the ray passes nearest the centre
    lateral = np.abs(v[:, 0] * cy - v[:, 1] * cx) / rho
    z = sensor_height_m + (h - sensor_height_m) * (along / rho)
    crossed = (along > 0) & (lateral <= radius_m) & (z >= floor_m) & (z <= ceiling_m)
    return int(np.count_nonzero(crossed))

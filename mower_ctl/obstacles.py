"""Obstacle memory: detections of successive scans merged into a short-lived map.

A thin obstacle far away is hit by only a few beams and drops in and out of single scans;
a planner fed scan by scan would see the world flicker and switch sides around obstacles.
Detections within ``match_m`` of a remembered obstacle refresh it (position and radius
smoothed); an obstacle not seen for ``memory_s`` is forgotten (a person who walked away).
Pure: row-frame arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class _Remembered:
    s_m: float
    d_m: float
    radius_m: float
    last_seen_s: float
    hits: int = 1
    person: bool = False  # once it could be a person, it stays one while remembered


class ObstacleMemory:
    def __init__(self, match_m: float = 0.35, memory_s: float = 4.0, alpha: float = 0.3):
        self.match_m = match_m
        self.memory_s = memory_s
        self.alpha = alpha  # smoothing of a refreshed obstacle's position and radius
        self.items: list[_Remembered] = []

    def update(
        self,
        sd: np.ndarray,
        radii: np.ndarray,
        now_s: float,
        persons: np.ndarray | None = None,
    ) -> None:
        """Merge one scan's detections (row frame) taken at ``now_s``; ``persons`` marks
        those that could be a person."""
        a = self.alpha
        radii = np.asarray(radii).reshape(-1)
        flags = np.zeros(len(radii), dtype=bool) if persons is None else np.asarray(persons)
        for (s, d), r, person in zip(
            np.asarray(sd).reshape(-1, 2), radii, flags.reshape(-1), strict=True
        ):
            best, best_dist = None, self.match_m
            for it in self.items:
                dist = float(np.hypot(it.s_m - s, it.d_m - d))
                if dist <= best_dist:
                    best, best_dist = it, dist
            if best is None:
                self.items.append(_Remembered(float(s), float(d), float(r), now_s, 1, bool(person)))
            else:
                best.person |= bool(person)
                best.s_m += a * (s - best.s_m)
                best.d_m += a * (d - best.d_m)
                best.radius_m = max(best.radius_m * (1 - a) + a * r, r)  # never shrink below
                best.last_seen_s = now_s
                best.hits += 1
        self.items = [it for it in self.items if now_s - it.last_seen_s <= self.memory_s]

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

    def persons(self, now_s: float, seen_within_s: float) -> np.ndarray:
        """(M,) bool, in the order of :meth:`arrays`: could be a person and seen within
        ``seen_within_s`` (a person is seen in every scan; one who walked away is gone
        sooner than a thin obstacle that drops out of single scans)."""
        return np.array(
            [it.person and now_s - it.last_seen_s <= seen_within_s for it in self.items],
            dtype=bool,
        )

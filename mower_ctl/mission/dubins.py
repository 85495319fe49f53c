"""Dubins paths: the shortest forward-only paths of bounded curvature between two poses.

The six words (LSL, RSR, LSR, RSL, RLR, LRL) after Shkel and Lumelsky, "Classification of
the Dubins set" (2001), in the normalized form (turning radius 1): ``d`` the distance between
the poses, ``a`` and ``b`` their headings relative to the line joining them. A path is three
segments, each a turn left (L), right (R) or straight (S) of a normalized length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


def _mod2pi(x: float) -> float:
    return x - TWO_PI * math.floor(x / TWO_PI)


@dataclass(frozen=True, slots=True)
class DubinsPath:
    start: tuple[float, float, float]  # x_m, y_m, yaw_rad
    radius_m: float
    word: str
    params: tuple[float, float, float]  # normalized segment lengths

    @property
    def length_m(self) -> float:
        return self.radius_m * sum(self.params)

    @property
    def turning_rad(self) -> float:
        """Total absolute heading change over the arcs."""
        return sum(p for p, c in zip(self.params, self.word, strict=True) if c != "S")

    @property
    def is_csc(self) -> bool:
        return self.word[1] == "S"

    def sample(self, step_m: float) -> np.ndarray:
        """(N, 4) poses x, y, yaw, curvature along the path every ``step_m`` or less,
        both ends included (the curvature of the segment a pose starts)."""
        out = [(*self.start, 0.0)]
        x, y, th = self.start
        r = self.radius_m
        for seg, p in zip(self.word, self.params, strict=True):
            length = p * r
            n = max(1, math.ceil(length / step_m))
            k = {"L": 1.0 / r, "R": -1.0 / r, "S": 0.0}[seg]
            out[-1] = (*out[-1][:3], k)
            for i in range(1, n + 1):
                out.append((*_advance(x, y, th, seg, p * i / n, r), k))
            x, y, th = out[-1][:3]
        return np.array(out, float)

    def end(self) -> tuple[float, float, float]:
        x, y, th = self.start
        for seg, p in zip(self.word, self.params, strict=True):
            x, y, th = _advance(x, y, th, seg, p, self.radius_m)
        return x, y, th


def _advance(x: float, y: float, th: float, seg: str, t: float, r: float):
    if seg == "L":
        return (
            x + r * (math.sin(th + t) - math.sin(th)),
            y - r * (math.cos(th + t) - math.cos(th)),
            th + t,
        )
    if seg == "R":
        return (
            x - r * (math.sin(th - t) - math.sin(th)),
            y + r * (math.cos(th - t) - math.cos(th)),
            th - t,
        )
    return x + r * t * math.cos(th), y + r * t * math.sin(th), th


def _word(word: str, d: float, a: float, b: float) -> tuple[float, float, float] | None:
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    if word == "LSL":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        if p2 < 0:
            return None
        t1 = math.atan2(cb - ca, d + sa - sb)
        return _mod2pi(t1 - a), math.sqrt(p2), _mod2pi(b - t1)
    if word == "RSR":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        if p2 < 0:
            return None
        t1 = math.atan2(ca - cb, d - sa + sb)
        return _mod2pi(a - t1), math.sqrt(p2), _mod2pi(t1 - b)
    if word == "LSR":
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        t2 = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        return _mod2pi(t2 - a), p, _mod2pi(t2 - b)
    if word == "RSL":
        p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        t2 = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        return _mod2pi(a - t2), p, _mod2pi(b - t2)
    if word == "RLR":
        c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        if abs(c) > 1:
            return None
        phi = math.atan2(ca - cb, d - sa + sb)
        p = _mod2pi(TWO_PI - math.acos(c))
        t = _mod2pi(a - phi + p / 2)
        return t, p, _mod2pi(a - b - t + p)
    # LRL
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(c) > 1:
        return None
    phi = math.atan2(ca - cb, d + sa - sb)
    p = _mod2pi(TWO_PI - math.acos(c))
    t = _mod2pi(-a - phi + p / 2)
    return t, p, _mod2pi(b - a - t + p)


def dubins_paths(
    start: tuple[float, float, float], goal: tuple[float, float, float], radius_m: float
) -> list[DubinsPath]:
    """Every Dubins word that joins the poses, shortest first."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy) / radius_m
    theta = _mod2pi(math.atan2(dy, dx)) if d > 1e-12 else 0.0
    a, b = _mod2pi(start[2] - theta), _mod2pi(goal[2] - theta)
    out = []
    for w in WORDS:
        p = _word(w, d, a, b)
        if p is not None:
            out.append(DubinsPath(tuple(map(float, start)), radius_m, w, p))
    return sorted(out, key=lambda q: q.length_m)

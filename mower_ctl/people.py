"""People near the robot: what stops the blade and what stops the robot. Pure.

An obstacle that could be a person (perception's height and width bounds, not on a tree
row) is a person here, whether it stood there before the start or walked in later:

* **the blade** stops while any person's surface lies within ``blade_danger_radius_m`` of
  the blade (the vehicle's reference point, under the deck);
* **the robot** stops while any person comes within ``half_width_m + person_clearance_m`` of
  the first ``person_stop_distance_m`` of the planned path (the ground the vehicle is about
  to sweep, grown by the clearance it must keep). The planner routes around people with that
  clearance (the controller inflates them by it); where the lane leaves less room, the
  path runs closer, and the robot stops and waits here until the person has gone.

Positions are in the vehicle frame (x forward, y left, metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_ctl.config.control import SafetyConfig
from mower_ctl.planning.evaluation import segment_point_distances


@dataclass(frozen=True, slots=True)
class PeopleCheck:
    near_blade: bool
    ahead: bool
    nearest_m: float  # from the vehicle's reference point to the nearest person's surface


NOBODY = PeopleCheck(False, False, math.inf)


def path_stretch(path_xy: np.ndarray | None, length_m: float) -> np.ndarray:
    """The first ``length_m`` of a path that starts at the vehicle (straight ahead without
    one), as a polyline of at least two points."""
    if path_xy is None or len(path_xy) < 2:
        return np.array([[0.0, 0.0], [length_m, 0.0]])
    p = np.asarray(path_xy, dtype=float)
    seg = np.hypot(*np.diff(p, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] <= length_m:  # shorter than the stretch: the rest straight on
        last = p[-1] - p[-2]
        norm = math.hypot(*last)
        u = last / norm if norm > 1e-9 else np.array([1.0, 0.0])
        return np.vstack([p, p[-1] + u * (length_m - arc[-1])])
    k = int(np.searchsorted(arc, length_m))
    f = (length_m - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-12)
    return np.vstack([p[:k], p[k - 1] + f * (p[k] - p[k - 1])])


def check_people(
    xy_m: np.ndarray,
    radii_m: np.ndarray,
    path_xy: np.ndarray | None,
    cfg: SafetyConfig,
    half_width_m: float,
) -> PeopleCheck:
    """People at ``xy_m`` (N, 2) of radii ``radii_m`` against the planned path (vehicle
    frame, starting at the vehicle; None: straight ahead)."""
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return NOBODY
    r = np.asarray(radii_m, dtype=float).reshape(-1)
    surface = np.hypot(xy[:, 0], xy[:, 1]) - r
    near_blade = bool(np.any(surface <= cfg.blade_danger_radius_m))
    p = path_stretch(path_xy, cfg.person_stop_distance_m)
    to_path = segment_point_distances(p[:-1], p[1:], xy).min(axis=0) - r
    # beside or behind the rear half the robot moves away: only a disc reaching ahead counts
    reaches_ahead = xy[:, 0] + r > 0.0
    ahead = bool(np.any(reaches_ahead & (to_path <= half_width_m + cfg.person_clearance_m)))
    return PeopleCheck(near_blade, ahead, float(max(surface.min(), 0.0)))

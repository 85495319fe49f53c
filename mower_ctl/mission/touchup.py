"""Re-mowing an obstacle's shadow: the touch-up after a pass that swerved round an obstacle.

The paper's planner takes a pass round an obstacle on or near its line over the reach of
its repulsion (metres before and after it), and no later pass of the plan mows the band it
left (docs/missions.md, "Coverage"). A pass ends; the remembered obstacles (not people)
whose planner disc (radius + ``control.obstacle_inflation_m``) reaches into the band it cut,
and beside which it swerved so far off its line that the band left is
``mission.touch_up_min_band_m`` wide or wider (the swerve less ``overlap_m``), get a
touch-up. The robot drives the pass's line twice more before the planned turn: back along
it (T1) and forward again (T2). Each leaves the line only to go round the obstacles as
tightly as the stop zone allows, T1 on one side and T2 on the other, so the blade passes
both sides of each obstacle. T2 ends where the pass ended, so the plan's own turn follows
it unchanged.

Round an obstacle the path keeps ``clearance_m(r)`` = r + the stop zone's half width +
``ZONE_MARGIN_M`` from its centre: the obstacle stays outside the stop zone's band about the
path (the robot slows in the slow zone; it does not stop). The bulb is two arcs of the
turning radius (out and back, turning by at most ``MAX_SLOPE_RAD``) with a straight between
them where the excursion is larger than the arcs make: its curvature is never above the
turns' own. Several obstacles take the largest excursion each place asks for, and where two
bulbs meet, the valley between them is filled by an arc of the turning radius
(:func:`close_valleys`): the larger of a bulb going down and the next coming up is a corner
of up to twice MAX_SLOPE_RAD, which no robot follows. On campaign seed 1's orchard 111 such
a corner (106 degrees in 0.18 m, 0.8 m before a 0.35 m cylinder, on the line towards it)
carried the robot straight on into the cylinder while the path turned away.

The whole leg (turn, T1, turn, T2, the plan's turn) is followed like a headland turn (on its
curvature, the stop and slow zones along it) and must fit the turning space (trunks, fence,
keep-outs) as turns do. A side that does not fit takes the other side's path, and a
touch-up that fits neither way is left out (logged, counted). Pure: poses in, poses out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from mower_ctl.config.control import MissionConfig
from mower_ctl.mission.plan import PlannedPass
from mower_ctl.mission.turns import SAMPLE_M, NoTurn, Turn, TurnSpace, plan_turn

# beyond the stop zone's band, the obstacle's edge from the planned path (pure pursuit cut
# inside a bulb's arc of the turning radius by about 0.06 m; the turns' own law keeps within
# 0.05 m of it, mission/drive.py)
ZONE_MARGIN_M = 0.15
SWERVE_REACH_M = 4.0  # a pass's swerve is looked for this far before and after an obstacle
CLEARANCE_SLACK_M = 0.01  # the sampled path may pass this much nearer than the clearance
MAX_ROUNDS = 4  # obstacles taken into a touch-up's line as it meets them, at most so often
MAX_SLOPE_RAD = math.radians(60.0)  # the bulb leaves the line at most this steeply


@dataclass(frozen=True, slots=True)
class Shadow:
    """A remembered obstacle in a pass's drive frame (s along the pass, d to its left)."""

    s_m: float
    d_m: float
    radius_m: float


def shadows(
    p: PlannedPass,
    obstacles_sd: np.ndarray,
    radii_m: np.ndarray,
    persons: np.ndarray,
    driven_sd: np.ndarray,
    m: MissionConfig,
    inflation_m: float,
) -> list[Shadow]:
    """The obstacles (drive frame of ``p``, not people) whose planner disc reaches into the
    band the pass cut, along its length, and beside which the robot (``driven_sd``, its
    positions along the pass) swerved off the line by more than ``overlap_m`` +
    ``touch_up_min_band_m``: the band it left is that wide."""
    out = []
    swerve = m.overlap_m + m.touch_up_min_band_m
    for (s, d), r, person in zip(obstacles_sd, radii_m, persons, strict=True):
        if person or not (0.0 <= s <= p.length_m):
            continue
        if abs(d) >= m.cut_width_m / 2.0 + r + inflation_m:
            continue
        near = np.abs(driven_sd[:, 0] - s) <= SWERVE_REACH_M if len(driven_sd) else []
        if len(driven_sd) and np.abs(driven_sd[near, 1]).max(initial=0.0) > swerve:
            out.append(Shadow(float(s), float(d), float(r)))
    return out


def known(
    obstacles_sd: np.ndarray, radii_m: np.ndarray, persons: np.ndarray, person_clearance_m: float
) -> list[Shadow]:
    """Everything remembered, as discs a touch-up must keep its clearance from: people
    grown by the clearance the robot keeps from them."""
    return [
        Shadow(float(s), float(d), float(r + (person_clearance_m if person else 0.0)))
        for (s, d), r, person in zip(obstacles_sd, radii_m, persons, strict=True)
    ]


def bulb_excursion_m(
    u_m: np.ndarray, height_m: float, radius_m: float, top_radius_m: float | None = None
) -> np.ndarray:
    """How far off the line a bulb of ``height_m`` is at ``u_m`` from its top: an arc of
    ``top_radius_m`` (default ``radius_m``) about the obstacle, an arc of ``radius_m`` back
    onto the line, each turning by at most MAX_SLOPE_RAD, joined by a straight where that is
    not enough. A top arc at least as wide as the clearance keeps the clearance all round."""
    u = np.abs(np.asarray(u_m, dtype=float))
    if height_m <= 0.0:
        return np.zeros_like(u)
    r, rt = radius_m, radius_m if top_radius_m is None else top_radius_m
    theta = min(math.acos(max(1.0 - height_m / (r + rt), -1.0)), MAX_SLOPE_RAD)
    rise = (r + rt) * (1.0 - math.cos(theta))  # what the two arcs give
    straight = max(height_m - rise, 0.0) / math.sin(theta)  # along the straight
    u1 = rt * math.sin(theta)  # the top arc ends
    u2 = u1 + straight * math.cos(theta)  # the straight ends
    u3 = u2 + r * math.sin(theta)  # back on the line
    y = np.zeros_like(u)
    top = u <= u1
    y[top] = height_m - rt + np.sqrt(np.maximum(rt * rt - u[top] ** 2, 0.0))
    mid = (u > u1) & (u <= u2)
    y[mid] = height_m - rt * (1.0 - math.cos(theta)) - (u[mid] - u1) * math.tan(theta)
    low = (u > u2) & (u < u3)
    y[low] = r - np.sqrt(np.maximum(r * r - (u[low] - u3) ** 2, 0.0))
    return y


def close_valleys(y: np.ndarray, step_m: float, radius_m: float) -> np.ndarray:
    """The excursion ``y`` (sampled every ``step_m`` along the line, on the line beyond its
    ends) with each valley narrower than a disc of ``radius_m`` filled by an arc of it: the
    closing of the region between the line and the path by that disc (dilated, then eroded).
    Never lower than ``y``, and its end samples are those of ``y`` (the line joins the turns
    there). A bulb alone, whose arcs onto the line are of that radius, stays as it is but at
    its feet, where the sampled closing lifts it off the line by up to 4.7 cm at 0.1 m steps
    (measured over radii 0.1-0.5 m, offsets within 0.4 m and places between samples; 1.1 cm
    at 0.025 m: the error is the sampling's, first order in the step)."""
    y = np.asarray(y, dtype=float)
    k = int(radius_m / step_m + 1e-9)
    if k < 1 or len(y) < 2:
        return y.copy()
    u = np.arange(-k, k + 1) * step_m
    disc = np.sqrt(np.maximum(radius_m * radius_m - u * u, 0.0))
    padded = np.concatenate([np.zeros(2 * k), y, np.zeros(2 * k)])
    grown = (sliding_window_view(padded, 2 * k + 1) + disc).max(axis=1)
    out = np.maximum((sliding_window_view(grown, 2 * k + 1) - disc).min(axis=1), y)
    out[[0, -1]] = y[[0, -1]]
    return out


def clearance_m(radius_m: float, stop_half_width_m: float) -> float:
    return radius_m + stop_half_width_m + ZONE_MARGIN_M


def line_round(
    length_m: float,
    obstacles: list[Shadow],
    side: int,
    turn_radius_m: float,
    stop_half_width_m: float,
) -> np.ndarray:
    """(N, 2) the pass line from s = 0 to ``length_m`` (drive frame), leaving it on ``side``
    (+1 left, -1 right) round each obstacle at its clearance; where two bulbs meet off the
    line, the valley filled (:func:`close_valleys`: the run of samples it lifts about the
    meeting). A bulb that meets no other is as :func:`bulb_excursion_m` draws it."""
    n = max(2, math.ceil(length_m / SAMPLE_M) + 1)
    s = np.linspace(0.0, length_m, n)
    if not obstacles:
        return np.column_stack([s, np.zeros(n)])
    bulbs = np.zeros((len(obstacles), n))
    for j, o in enumerate(obstacles):
        c = clearance_m(o.radius_m, stop_half_width_m)
        height = c + side * o.d_m
        top = max(turn_radius_m, c)
        bulbs[j] = bulb_excursion_m(s - o.s_m, height, turn_radius_m, top)
    y = bulbs.max(axis=0)
    owner = bulbs.argmax(axis=0)
    meet = np.flatnonzero((owner[1:] != owner[:-1]) & (y[1:] > 0.0) & (y[:-1] > 0.0))
    if len(meet):
        closed = close_valleys(y, s[1] - s[0], turn_radius_m)
        # the runs of samples the fill lifts that hold a meeting: each valley's arc
        lifted = np.concatenate([[False], closed > y, [False]])
        edges = np.flatnonzero(np.diff(lifted.astype(np.int8)))
        out = y.copy()
        for a, b in zip(edges[::2], edges[1::2], strict=True):  # samples a .. b - 1
            if np.any((meet >= a - 1) & (meet < b)):
                out[a:b] = closed[a:b]
        y = out
    return np.column_stack([s, side * y])


def _too_near(sd: np.ndarray, others: list[Shadow], stop_half_width_m: float) -> list[Shadow]:
    """Those of ``others`` the path ``sd`` passes nearer than their clearance."""
    return [
        o
        for o in others
        if np.hypot(sd[:, 0] - o.s_m, sd[:, 1] - o.d_m).min()
        < clearance_m(o.radius_m, stop_half_width_m) - CLEARANCE_SLACK_M
    ]


def side_line(
    length_m: float,
    found: list[Shadow],
    others: list[Shadow],
    side: int,
    turn_radius_m: float,
    stop_half_width_m: float,
) -> np.ndarray | None:
    """The line round ``found`` on ``side`` and round whatever else it would pass too near
    (taken in as it comes, a few times); None when it still passes something too near or
    leaves the line at the pass's ends."""
    bulbs = list(found)
    for _ in range(MAX_ROUNDS):
        sd = line_round(length_m, bulbs, side, turn_radius_m, stop_half_width_m)
        near = _too_near(sd, [*found, *others], stop_half_width_m)
        if not near:
            on_line_at_ends = abs(sd[0, 1]) < 1e-6 and abs(sd[-1, 1]) < 1e-6
            return sd if on_line_at_ends else None
        extra = [o for o in near if o not in bulbs]
        if not extra:
            return None
        bulbs.extend(extra)
    return None


def _poses(p: PlannedPass, sd: np.ndarray) -> np.ndarray:
    """(N, 4) ENU poses (x, y, yaw, curvature) along drive-frame points of ``p``."""
    xy = p.drive_frame.to_enu_array(sd)
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    yaw = np.append(yaw, yaw[-1])
    step = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    k = np.append(np.diff(np.unwrap(yaw))[:-1] / step[:-1], [0.0, 0.0])
    return np.column_stack([xy, yaw, k])


def touch_up(
    p: PlannedPass,
    then: Turn,
    found: list[Shadow],
    others: list[Shadow],
    space: TurnSpace,
    turn_radius_m: float,
    allow_pivot: bool,
    stop_half_width_m: float,
) -> Turn:
    """The leg from the end of pass ``p`` round its ``found`` obstacles and back to where it
    ended, then ``then`` (the plan's turn to the next pass); ``others`` (all else remembered,
    people grown) are kept at their clearance too. Raises NoTurn when it fits neither way."""
    x1, y1, yaw = p.end_pose()
    x0, y0, _ = p.start_pose()
    back = (x1, y1, yaw + math.pi)
    lines = {}
    for side in (1, -1):
        sd = side_line(p.length_m, found, others, side, turn_radius_m, stop_half_width_m)
        poses = _poses(p, sd) if sd is not None else None
        lines[side] = poses if poses is not None and space.fits(poses) else None
    if lines[1] is None and lines[-1] is None:
        raise NoTurn("no room round the obstacles on either side")
    fwd = lines[-1] if lines[-1] is not None else lines[1]
    rev_line = lines[1] if lines[1] is not None else lines[-1]
    rev = _poses(p, p.drive_frame.to_row_array(rev_line[::-1, :2]))
    out = plan_turn(p.end_pose(), back, space, turn_radius_m, allow_pivot)
    turn_back = plan_turn((x0, y0, yaw + math.pi), (x0, y0, yaw), space, turn_radius_m, allow_pivot)
    parts = [out.poses, rev[1:], turn_back.poses[1:], fwd[1:], then.poses[1:]]
    poses = np.vstack(parts)
    length = out.length_m + turn_back.length_m + then.length_m
    for line in (fwd, rev):
        length += float(np.hypot(*np.diff(line[:, :2], axis=0).T).sum())
    return Turn("touch-up", poses, length, out.exit_m, "touch-up", then.headland_depth_m)


def min_obstacle_gap_m(leg: Turn, p: PlannedPass, obstacles: list[Shadow]) -> float:
    """The smallest distance from the leg's path to an obstacle's edge."""
    sd = p.drive_frame.to_row_array(leg.poses[:, :2])
    return min(
        float(np.hypot(sd[:, 0] - o.s_m, sd[:, 1] - o.d_m).min()) - o.radius_m for o in obstacles
    )

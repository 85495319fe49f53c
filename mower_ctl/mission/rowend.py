"""A pass's end against the LiDAR: the map's last trunks where the LiDAR sees the rows end.

While a pass is driven, the row members perception finds (trunks on the lane's two rows,
``Seen.row_members_enu_m``) are kept. At the pass's end each of the lane's rows is checked:
the LiDAR must have seen a trunk within ``tolerance_m`` of the map's last tree in the
driving direction, and no trunk of the row more than ``tolerance_m`` beyond it. Either
disagreement is a reason to stop (the map or the robot's position is wrong), never a guess.
A row is judged only when the robot came within ``VIEW_M`` of its last tree.
"""

from __future__ import annotations

import numpy as np

from mower_ctl.mission.lanes import Lane

ROW_BAND_M = 0.35  # a member this close to a row's trunk line is that row's
VIEW_M = 6.0


def row_end_disagreement(
    members_enu_m: np.ndarray,
    lane: Lane,
    forward: bool,
    end_enu_m: tuple[float, float],
    tolerance_m: float,
) -> str | None:
    """None when the LiDAR's trunks agree with the map at this end of the lane, else why."""
    f = lane.frame
    sd = f.to_row_array(np.asarray(members_enu_m, float).reshape(-1, 2))
    sign = 1.0 if forward else -1.0
    for side, row in (("right", lane.right), ("left", lane.left)):
        trees = f.to_row_array(row.trees_enu_m)
        if not len(trees):  # every tree of the row is missing: no end to check it against
            continue
        k = int(np.argmax(sign * trees[:, 0]))
        last = trees[k]
        if np.hypot(*(f.to_enu(*last) - np.asarray(end_enu_m))) > VIEW_M:
            continue
        line = np.array([lane.d_at(side, s) for s in sd[:, 0]]) if len(sd) else np.zeros(0)
        mine = sd[np.abs(sd[:, 1] - line) <= ROW_BAND_M] if len(sd) else sd
        beyond = sign * (mine[:, 0] - last[0]) > tolerance_m
        if beyond.any():
            far = float((sign * (mine[beyond, 0] - last[0])).max())
            return (
                f"row_end_mismatch: row {row.id} goes on {far:.2f} m beyond the map's last "
                f"tree (the LiDAR sees its trunks; the map says it ends)"
            )
        if not len(mine) or np.hypot(*(mine - last).T).min() > tolerance_m:
            return (
                f"row_end_mismatch: row {row.id}: no trunk where the map's last tree stands "
                f"(within {tolerance_m:g} m)"
            )
    return None

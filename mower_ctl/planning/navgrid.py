"""Occupancy grids of a lane and geodesic distances over them (scipy csgraph, C speed).

Used twice, for two different jobs:
- :func:`solvable`: the randomized benchmark counts a layout only if a grid search finds a
  path that keeps a clearance from every obstacle centre and stays inside the tree rows;
- :class:`NavigationFunction`: the geodesic distance to the goal through free space, the
  local-minimum-free attraction of the ``improved-plus`` method (Barraquand and Latombe's
  numerical potential field).
Row frame: s along the row, d lateral, metres; cell (i, j) has centre
(s_min + i h, d_min + j h).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

# The "forward" neighbour offsets; with undirected graphs they give 16-connectivity, whose
# distances overestimate straight lines by at most 2.7 % (8-connectivity: 8.2 %). Each
# offset lists the cells the move passes through, which must be free too (no corner cuts).
_OFFSETS = (
    ((1, 0), ()),
    ((0, 1), ()),
    ((1, 1), ((1, 0), (0, 1))),
    ((1, -1), ((1, 0), (0, -1))),
    ((2, 1), ((1, 0), (1, 1))),
    ((1, 2), ((0, 1), (1, 1))),
    ((2, -1), ((1, 0), (1, -1))),
    ((1, -2), ((0, -1), (1, -1))),
)


@dataclass(frozen=True, slots=True)
class Grid:
    s_min_m: float
    d_min_m: float
    cell_m: float
    ns: int
    nd: int

    @staticmethod
    def covering(s_lo: float, s_hi: float, d_lo: float, d_hi: float, cell_m: float) -> Grid:
        ns = int(np.floor((s_hi - s_lo) / cell_m)) + 1
        nd = int(np.floor((d_hi - d_lo) / cell_m)) + 1
        return Grid(s_lo, d_lo, cell_m, ns, nd)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.s_min_m + self.cell_m * np.arange(self.ns)
        d = self.d_min_m + self.cell_m * np.arange(self.nd)
        return np.meshgrid(s, d, indexing="ij")

    def index(self, p: np.ndarray) -> tuple[int, int]:
        i = int(round((p[0] - self.s_min_m) / self.cell_m))
        j = int(round((p[1] - self.d_min_m) / self.cell_m))
        return min(max(i, 0), self.ns - 1), min(max(j, 0), self.nd - 1)


def grid_distance_m(ds_m: np.ndarray | float, dd_m: np.ndarray | float) -> np.ndarray:
    """Length of the shortest move sequence of :data:`_OFFSETS` covering (ds, dd) in a free
    grid: the metric of the geodesic distances here (an exact straight line along the axes,
    the diagonals and the knight's moves, up to 2.7 % longer between them). With x >= y the
    absolute offsets: ``x + (sqrt 5 - 2) y`` for y <= x / 2, else ``(x - y) sqrt 5 + (2 y -
    x) sqrt 2``."""
    a, b = np.abs(np.asarray(ds_m, float)), np.abs(np.asarray(dd_m, float))
    x, y = np.maximum(a, b), np.minimum(a, b)
    return np.where(
        2.0 * y <= x,
        x + (math.sqrt(5.0) - 2.0) * y,
        (x - y) * math.sqrt(5.0) + (2.0 * y - x) * math.sqrt(2.0),
    )


def centre_distance(
    grid: Grid, obstacles: np.ndarray, radii: np.ndarray, cap_m: float = np.inf
) -> np.ndarray:
    """(ns, nd) distance from each cell centre to the nearest obstacle *surface*.

    Distances beyond ``cap_m`` are not needed by the callers and read ``inf``: each obstacle
    then touches only the patch of cells within its radius plus the cap.
    """
    out = np.full((grid.ns, grid.nd), np.inf)
    h = grid.cell_m
    s_axis = grid.s_min_m + h * np.arange(grid.ns)
    d_axis = grid.d_min_m + h * np.arange(grid.nd)
    for (s0, d0), r in zip(obstacles, radii, strict=True):
        reach = r + cap_m if np.isfinite(cap_m) else np.inf
        i0 = max(0, int(np.floor((s0 - reach - grid.s_min_m) / h))) if np.isfinite(reach) else 0
        i1 = (
            min(grid.ns, int(np.ceil((s0 + reach - grid.s_min_m) / h)) + 1)
            if np.isfinite(reach)
            else grid.ns
        )
        j0 = max(0, int(np.floor((d0 - reach - grid.d_min_m) / h))) if np.isfinite(reach) else 0
        j1 = (
            min(grid.nd, int(np.ceil((d0 + reach - grid.d_min_m) / h)) + 1)
            if np.isfinite(reach)
            else grid.nd
        )
        if i0 >= i1 or j0 >= j1:
            continue
        dist = np.hypot(s_axis[i0:i1, None] - s0, d_axis[None, j0:j1] - d0) - r
        np.minimum(out[i0:i1, j0:j1], dist, out=out[i0:i1, j0:j1])
    if np.isfinite(cap_m):
        out[out > cap_m] = np.inf
    return out


def _edges(free: np.ndarray, weight: np.ndarray) -> coo_matrix:
    """Undirected 16-connected graph over free cells; edge cost = length x mean cell weight."""
    ns, nd = free.shape
    idx = np.arange(ns * nd).reshape(ns, nd)
    rows, cols, vals = [], [], []

    for (di, dj), through in _OFFSETS:
        # sources a and targets b = a + (di, dj), clipped so that every target exists
        a = (slice(0, ns - di), slice(max(0, -dj), nd - max(0, dj)))
        b = (slice(di, ns), slice(max(0, dj), nd - max(0, -dj)))
        ok = free[a] & free[b]
        for ti, tj in through:
            ok &= free[ti : ns - di + ti, max(0, -dj) + tj : nd - max(0, dj) + tj]
        step = math.hypot(di, dj)
        rows.append(idx[a][ok])
        cols.append(idx[b][ok])
        vals.append(step * 0.5 * (weight[a][ok] + weight[b][ok]))
    n = ns * nd
    return coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )


def solvable(
    start: np.ndarray,
    goal: np.ndarray,
    obstacles: np.ndarray,
    width_m: float,
    clearance_m: float = 0.3,
    row_margin_m: float = 0.2,
    cell_m: float = 0.05,
) -> bool:
    """True when a grid path joins start and goal keeping ``clearance_m`` from every obstacle
    centre and ``row_margin_m`` inside the tree rows (|d| <= L/2 - margin)."""
    half = width_m / 2.0 - row_margin_m
    lo = min(start[0], goal[0]) - 1.0
    hi = max(start[0], goal[0]) + 1.0
    grid = Grid.covering(lo, hi, -half, half, cell_m)
    clear = centre_distance(grid, obstacles, np.zeros(len(obstacles)), cap_m=clearance_m + cell_m)
    free = clear >= clearance_m
    si, gi = grid.index(start), grid.index(goal)
    if not (free[si] and free[gi]):
        return False
    graph = _edges(free, np.ones(free.shape))
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(free.shape)
    return bool(labels[si] == labels[gi])


@dataclass(frozen=True, slots=True)
class NavParams:
    hard_clearance_m: float  # beyond an obstacle's radius: blocked
    soft_clearance_m: float  # beyond an obstacle's radius: cost rises inside this
    row_hard_m: float  # blocked within this of a tree row
    row_soft_m: float
    cell_m: float
    lookahead_m: float = 0.4
    soft_weight: float = 4.0


class NavigationFunction:
    """Geodesic distance to the goal through the free lane, with soft clearance costs.

    ``value(P)`` interpolates it bilinearly at points (P, 2). Blocked cells hold the value of
    their nearest free cell plus a steep slope, so the descent leads out of them too.
    """

    def __init__(
        self,
        goal: np.ndarray,
        obstacles: np.ndarray,
        radii: np.ndarray,
        width_m: float,
        s_range: tuple[float, float],
        p: NavParams,
    ):
        half = width_m / 2.0
        self.grid = g = Grid.covering(s_range[0], s_range[1], -half, half, p.cell_m)
        S, D = g.centres()
        surf = centre_distance(g, obstacles, radii, cap_m=p.soft_clearance_m + p.cell_m)
        row = half - np.abs(D)
        free = (surf >= p.hard_clearance_m) & (row >= p.row_hard_m)
        soft_o = np.clip(
            (p.soft_clearance_m - surf) / max(p.soft_clearance_m - p.hard_clearance_m, 1e-9), 0, 1
        )
        soft_r = np.clip((p.row_soft_m - row) / max(p.row_soft_m - p.row_hard_m, 1e-9), 0, 1)
        weight = 1.0 + p.soft_weight * (soft_o**2 + soft_r**2)
        n = g.ns * g.nd
        inside = g.s_min_m <= goal[0] <= g.s_min_m + (g.ns - 1) * g.cell_m
        if inside:
            gi = g.index(goal)
            free[gi] = True
            graph = _edges(free, weight)
            source = gi[0] * g.nd + gi[1]
        else:
            # The goal lies beyond the grid (a controller window on a long row): a virtual
            # source joins the free cells of the end column that faces the goal, each at its
            # distance to the goal through a free lane in the grid's own metric. The field in
            # the window is then the field of a grid reaching the goal (the same values up to
            # a constant): with straight-line distances it was flat across the lane far from
            # the goal, and a robot off the goal's line was never led back to it.
            col = g.ns - 1 if goal[0] > g.s_min_m else 0
            j = np.flatnonzero(free[col])
            cell_s = g.s_min_m + col * g.cell_m
            cost = grid_distance_m(goal[0] - cell_s, goal[1] - (g.d_min_m + j * g.cell_m))
            cost = cost / g.cell_m
            base = _edges(free, weight)
            graph = coo_matrix(
                (
                    np.concatenate([base.data, cost]),
                    (
                        np.concatenate([base.row, col * g.nd + j]),
                        np.concatenate([base.col, np.full(len(j), n)]),
                    ),
                ),
                shape=(n + 1, n + 1),
            )
            source = n
        dist = dijkstra(graph, directed=False, indices=source)[:n] * p.cell_m
        dist = dist.reshape(free.shape)
        reach = np.isfinite(dist)
        self.reachable = reach
        self.free = free
        # free space cut off from the goal: per piece, the farthest s it reaches
        self._cut_labels: np.ndarray | None = None
        self._cut_s_max: np.ndarray | None = None
        cut = free & ~reach
        if cut.any():
            labels, n_cut = ndimage.label(cut, structure=np.ones((3, 3), dtype=bool))
            self._cut_labels = labels
            self._cut_s_max = np.asarray(
                ndimage.maximum(S, labels, index=np.arange(1, n_cut + 1)), float
            )
        if reach.any():
            # Unreachable cells: value of the nearest reachable cell plus a steep slope.
            dt, (ii, jj) = ndimage.distance_transform_edt(~reach, return_indices=True)
            fill = dist[ii, jj] + 10.0 * dt * p.cell_m
            dist = np.where(reach, dist, fill)
        self.values = dist

        self._flow_s, self._flow_d = self._descent_flow(goal, p.lookahead_m)
        # descent() reads four cells per call, many times per tick: Python floats in nested
        # lists index and multiply several times faster than numpy scalars
        self._flow_rows = (self._flow_s.tolist(), self._flow_d.tolist())
        self.descent_fn = self._bind_descent()

    def _descent_flow(self, goal: np.ndarray, lookahead_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Per cell, the unit direction of steepest descent toward the cells on a circle of
        ``lookahead_m`` (value drop per metre):
        the descent direction, well defined also on the ridges behind obstacles where the
        gradient is not. Within the look-ahead of the goal it points at the goal."""
        g = self.grid
        r = max(1, int(round(lookahead_m / g.cell_m)))
        ang = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
        offs = sorted({(int(round(r * np.cos(a))), int(round(r * np.sin(a)))) for a in ang})
        # Beyond the grid: the tree rows stay walls (inf); along the row the values go on
        # with slope 1 per metre, down toward a goal that lies beyond the end, else up.
        padded = np.pad(self.values, ((r, r), (r, r)), mode="edge")
        ramp = g.cell_m * np.arange(1, r + 1, dtype=float)[:, None]
        goal_hi = goal[0] > g.s_min_m + (g.ns - 1) * g.cell_m
        goal_lo = goal[0] < g.s_min_m
        padded[r + g.ns :] += -ramp if goal_hi else ramp
        padded[:r] += (-ramp if goal_lo else ramp)[::-1]
        padded[:, :r] = np.inf
        padded[:, r + g.nd :] = np.inf
        best_v = np.full(self.values.shape, np.inf)
        fs = np.zeros(self.values.shape)
        fd = np.zeros(self.values.shape)
        base = self.values
        for di, dj in offs:  # running argmin of the descent rate over the circle's cells
            n = math.hypot(di, dj)
            v = (padded[r + di : r + di + g.ns, r + dj : r + dj + g.nd] - base) / n
            better = v < best_v
            best_v[better] = v[better]
            fs[better] = di / n
            fd[better] = dj / n
        S, D = g.centres()
        to_s, to_d = goal[0] - S, goal[1] - D
        dist = np.hypot(to_s, to_d)
        close = dist <= lookahead_m
        safe = np.maximum(dist, 1e-9)
        return np.where(close, to_s / safe, fs), np.where(close, to_d / safe, fd)

    def reachable_at(self, p: np.ndarray) -> bool:
        return bool(self.reachable[self.grid.index(p)])

    def cut_off(self, path: np.ndarray, within_m: float = math.inf) -> bool:
        """Whether a point of ``path`` (N, 2) lies in free space with no way to the goal
        through free cells, and that free space ends (along +s) within ``within_m`` of the
        path's start: the lane is blocked that near ahead."""
        if self._cut_labels is None or self._cut_s_max is None:
            return False
        g = self.grid
        i = np.clip(np.rint((path[:, 0] - g.s_min_m) / g.cell_m).astype(int), 0, g.ns - 1)
        j = np.clip(np.rint((path[:, 1] - g.d_min_m) / g.cell_m).astype(int), 0, g.nd - 1)
        pieces = np.unique(self._cut_labels[i, j])
        pieces = pieces[pieces > 0]
        if not len(pieces):
            return False
        ends_m = self._cut_s_max[pieces - 1]
        return bool(np.min(ends_m) - float(path[0, 0]) <= within_m)

    def descent(self, s: float, d: float) -> tuple[float, float]:
        """Descent direction at (s, d): bilinear blend of the four cells' flow, or the
        nearest cell's where they disagree (a ridge)."""
        return self.descent_fn(s, d)

    def _bind_descent(self) -> Callable[[float, float], tuple[float, float]]:
        """:meth:`descent` with the grid and the flow bound once (a rollout calls it each
        step, tens of times a tick)."""
        g = self.grid
        s_min, d_min, cell = g.s_min_m, g.d_min_m, g.cell_m
        i_max, j_max = g.ns - 1.000001, g.nd - 1.000001
        FS, FD = self._flow_rows

        def descent(s: float, d: float) -> tuple[float, float]:
            fi = min(max((s - s_min) / cell, 0.0), i_max)
            fj = min(max((d - d_min) / cell, 0.0), j_max)
            i, j = int(fi), int(fj)
            ti, tj = fi - i, fj - j
            s0, s1, d0, d1 = FS[i], FS[i + 1], FD[i], FD[i + 1]
            w00, w10, w01, w11 = (1 - ti) * (1 - tj), ti * (1 - tj), (1 - ti) * tj, ti * tj
            vs = w00 * s0[j] + w10 * s1[j] + w01 * s0[j + 1] + w11 * s1[j + 1]
            vd = w00 * d0[j] + w10 * d1[j] + w01 * d0[j + 1] + w11 * d1[j + 1]
            if vs * vs + vd * vd < 0.25:
                ni, nj = i + (ti >= 0.5), j + (tj >= 0.5)
                return FS[ni][nj], FD[ni][nj]
            return vs, vd

        return descent

    def value(self, P: np.ndarray) -> np.ndarray:
        """The navigation function at points (P, 2), bilinear between cell centres."""
        g = self.grid
        fi = np.clip((P[:, 0] - g.s_min_m) / g.cell_m, 0, g.ns - 1.000001)
        fj = np.clip((P[:, 1] - g.d_min_m) / g.cell_m, 0, g.nd - 1.000001)
        i, j = fi.astype(int), fj.astype(int)
        ti, tj = fi - i, fj - j
        v = self.values
        return (
            v[i, j] * (1 - ti) * (1 - tj)
            + v[i + 1, j] * ti * (1 - tj)
            + v[i, j + 1] * (1 - ti) * tj
            + v[i + 1, j + 1] * ti * tj
        )

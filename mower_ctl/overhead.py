"""What stands above the vehicle's top, and what hangs: the returns at or above
``perception.overhead_m`` pass over the vehicle, the crowns' and branches' undersides hang
(``overhanging``), a person's upper body continues what stands below it (``reach_up``), and a
person hidden below by something nearer may be seen only above (``people_above``).

Pure functions over a scan's arrays; mower_ctl/perception.py runs them (docs/canopy.md says
why each rule is there and what it costs).
"""

from __future__ import annotations

import math

import numpy as np

from mower_ctl.clusters import (
    Cluster,
    cells_of,
    cluster_2d,
    could_be_person,
    describe_clusters,
)
from mower_ctl.config.lidar import MountPose, PerceptionConfig, cluster_grid_shape
from mower_ctl.geo import wrap_pi

OVERHANG_BIN_DEG = 0.25  # azimuth bins of the ring-below look-up (VLP-16 at 10 Hz: 0.2 deg)
OVERHANG_PAST_M = 0.2  # the ring below reached this much farther: it passed under the point
OVERHANG_PERSON_MARGIN_M = 0.1  # the gate at least this above the height that makes a person
OVERHANG_SAME_M = 0.4  # or met what itself hangs within this of the point's range


def overhang_gate_m(cfg: PerceptionConfig) -> float:
    """The height from which returns may hang: ``overhang_min_height_m`` (0: the test is
    off), and never below ``person_min_height_m`` + OVERHANG_PERSON_MARGIN_M, so a person
    keeps what makes a person below it."""
    if cfg.overhang_min_height_m <= 0:
        return 0.0
    return max(cfg.overhang_min_height_m, cfg.person_min_height_m + OVERHANG_PERSON_MARGIN_M)


def overhanging(
    points: np.ndarray,
    height_m: np.ndarray,
    ring_elevation_deg: tuple[float, ...],
    min_height_m: float,
) -> np.ndarray | None:
    """(N,) bool: points at ``min_height_m`` or higher (``height_m``, roughly above the
    ground) below which the beams of the next lower ring passed. Its nearest return in the
    point's azimuth bin and the two beside it lies OVERHANG_PAST_M or more farther; or it is
    a rising beam that returned nothing (the sky); or it met a point that itself hangs,
    within OVERHANG_SAME_M of this one's range (the rest of a crown above its lowest
    leaves). A point in front of which the ring below met something nearer (an obstacle
    hiding a trunk's foot, a bush below a person) does not hang: what stands below it is
    not known. None when the points carry no ring and azimuth (not the decoder's) or the
    test is off."""
    names = points.dtype.names
    if min_height_m <= 0 or not names or "ring" not in names or "azimuth_deg" not in names:
        return None
    n = len(points)
    out = np.zeros(n, dtype=bool)
    high = np.flatnonzero(np.asarray(height_m) >= min_height_m)
    if n == 0 or not len(high):
        return out
    ring = points["ring"].astype(np.intp)
    rings = int(ring.max()) + 1
    rho = np.hypot(points["x"], points["y"]).astype(np.float64)
    nb = int(math.ceil(360.0 / OVERHANG_BIN_DEG))
    az = points["azimuth_deg"]
    if not ((az >= 0.0) & (az < 360.0)).all():  # not the decoder's [0, 360) (or a NaN)
        az = np.mod(az, 360.0)
    b = (az / OVERHANG_BIN_DEG).astype(np.intp) % nb
    cell = ring * nb + b
    nearest = np.full(rings * nb, np.inf)  # per ring and bin: the nearest return
    np.minimum.at(nearest, cell, rho)
    # the high points above ring 0, sorted ring by ring and along each ring
    h = high[ring[high] > 0]
    az_h = points["azimuth_deg"][h]
    order = np.lexsort((az_h, ring[h]))  # by ring, then azimuth; ties in index order
    h, az_h = h[order], az_h[order]
    rh, bh, rho_h = ring[h], b[h], rho[h]
    # the ring below a high point, in its bin and both neighbours (the rings' firings are
    # offset in azimuth: a beam beside a trunk's edge is no beam under it)
    below_cells = (rh - 1)[None, :] * nb + (bh[None, :] + np.array([[-1], [0], [1]])) % nb
    cand = nearest[below_cells]
    j = np.argmin(cand, axis=0)
    cols = np.arange(len(h))
    below, below_cell = cand[j, cols], below_cells[j, cols]
    none = ~np.isfinite(below)
    rising = np.zeros(rings, dtype=bool)
    if len(ring_elevation_deg) >= rings:
        rising = np.asarray(ring_elevation_deg[:rings], dtype=float) > 0.0
    free = ((below >= rho_h + OVERHANG_PAST_M) & ~none) | (none & rising[rh - 1])
    # met at its own range: it hangs if what it met hangs, else it stands on it
    same = ~free & ~none & (np.abs(below - rho_h) <= OVERHANG_SAME_M)
    unknown = ~free & ~same  # the ring below met something nearer, or nothing
    # A run of high returns along a ring whose range changes by at most OVERHANG_SAME_M from
    # one to the next is one surface: most of it hanging, what could not be seen under hangs
    # with it (the strip of a crown behind a post, where the rings below met the post); what
    # stands on the return below it never does; in a run mostly not hanging, nothing does.
    # Runs split where the range jumps, at an azimuth gap (another surface) and between rings.
    cut = np.abs(np.diff(rho_h)) > OVERHANG_SAME_M
    cut |= np.diff(az_h) > 2.0 * OVERHANG_BIN_DEG
    cut |= np.diff(rh) != 0
    run = np.concatenate([[0], np.cumsum(cut)])
    run_len = np.bincount(run)
    # each ring's segment of the sorted high points; and the ring's points that are their
    # bin's nearest, in index order (of two at the same range the later one says), as bounds
    # into `writers`
    bounds = np.searchsorted(rh, np.arange(1, rings + 1))
    cell_h = cell[h]
    writers = np.flatnonzero(rho_h <= nearest[cell_h])
    writers = writers[np.lexsort((h[writers], rh[writers]))]
    w_bounds = np.searchsorted(rh[writers], np.arange(1, rings + 1))
    hangs = np.zeros(rings * nb, dtype=bool)  # per ring and bin: its nearest return hangs
    for r in range(1, rings):  # upwards: each ring reads the one below, final
        lo, hi = bounds[r - 1], bounds[r]
        if lo == hi:
            continue
        hang = free[lo:hi] | (same[lo:hi] & hangs[below_cell[lo:hi]])
        rr = run[lo:hi]
        r0 = rr[0]
        most = (np.bincount(rr - r0, weights=hang) / run_len[r0 : rr[-1] + 1])[rr - r0] > 0.5
        hang = most & (hang | unknown[lo:hi])
        out[h[lo:hi]] = hang
        w = writers[w_bounds[r - 1] : w_bounds[r]]
        hangs[cell_h[w]] = out[h[w]]
    return out


OVERHEAD_GAP_M = 0.1  # reach_up: a step up this high always joins (one return missed)
OVERHEAD_GAP_RINGS = 2.0  # and this many ring steps at the return's range (a ring missed)


def reach_up(
    labels: np.ndarray,
    height_m: np.ndarray,
    over_labels: np.ndarray,
    over_height_m: np.ndarray,
    over_range_m: np.ndarray,
    ring_step_rad: float,
) -> np.ndarray:
    """(M,) bool: which overhead returns stand on a cluster below the overhead height.

    ``labels``, ``height_m``: the clusters' returns below perception.overhead_m (their
    labels, -1 for none, and heights above the ground); ``over_*``: the overhead returns',
    each labelled by the clustering grid's cell under it (-1: over no cluster), and their
    horizontal ranges from the sensor. Upwards from a cluster's highest return, it takes
    each overhead return above it while no step from one to the next is higher than
    OVERHEAD_GAP_M plus OVERHEAD_GAP_RINGS ring steps at that return's range: a person's
    upper body or a trunk continues what stands below, a crown's underside 0.7 m over a
    clump of grass does not."""
    joined = np.zeros(len(over_labels), dtype=bool)
    on = np.flatnonzero(over_labels >= 0)
    if not len(on):
        return joined
    k = int(max(labels.max(initial=-1), over_labels.max())) + 1
    tops = np.full(k, -np.inf)
    body = labels >= 0
    np.maximum.at(tops, labels[body], np.asarray(height_m, dtype=np.float64)[body])
    lab, h = over_labels[on], np.asarray(over_height_m, dtype=np.float64)[on]
    allowed = OVERHEAD_GAP_M + OVERHEAD_GAP_RINGS * ring_step_rad * np.asarray(over_range_m)[on]
    order = np.lexsort((h, lab))  # by cluster, then upwards
    lab, h, allowed, on = lab[order], h[order], allowed[order], on[order]
    first = np.ones(len(lab), dtype=bool)
    first[1:] = lab[1:] != lab[:-1]
    below = np.empty(len(h))
    below[1:] = h[:-1]
    below[first] = tops[lab[first]]
    broken = np.cumsum(h - below > allowed)  # a step too high: nothing above it joins
    start = np.maximum.accumulate(np.where(first, np.arange(len(h)), 0))
    before = np.where(start > 0, broken[start - 1], 0)
    joined[on[broken == before]] = True
    return joined


def over_the_clusters(
    rows_xyz: np.ndarray,
    h: np.ndarray,
    overhead: np.ndarray,
    labels: np.ndarray,
    hn: np.ndarray,
    grid: np.ndarray,
    origin: tuple[float, float],
    mount: MountPose,
    cfg: PerceptionConfig,
    ring_step: float,
):
    """The returns above the overhead height (``overhead``, a mask over ``rows_xyz``):
    ``stands``, those that stand on a cluster (labels, heights, (M, 2) places:
    :func:`reach_up`, over the cluster's cells and the cells beside them, so a person's
    shoulders wider than the hips count), for describe_clusters; and ``loose``, the rest
    ((3, L) places and heights), where a person seen only above something nearer may be.
    Either None when there is none."""
    over = np.flatnonzero(overhead)
    if not len(over):
        return None, None
    oxy = rows_xyz.take(over, axis=1)
    oh = h[over]
    orange = np.hypot(oxy[0] - mount.x_m, oxy[1] - mount.y_m)
    # the cluster under each, and a second where its cell lies between two
    olab, second = cell_labels(grid, oxy[:2].T, cfg.cluster_cell_m, origin)
    # one climb per cluster through every return it may own (its own cells' and those it
    # shares with a neighbour): two climbs over halves could stop at a gap the other fills
    two = np.flatnonzero(second >= 0)
    lab = np.concatenate([olab, second[two]])
    idx = np.concatenate([np.arange(len(olab)), two])
    joined = reach_up(labels, hn, lab, oh[idx], orange[idx], ring_step)
    if not joined.any():
        return None, (oxy, oh)
    stands = (lab[joined], oh[idx[joined]], oxy[:2, idx[joined]].T)
    free = np.ones(len(olab), dtype=bool)
    free[idx[joined]] = False
    return stands, ((oxy[:, free], oh[free]) if free.any() else None)


def cell_labels(
    grid: np.ndarray, xy: np.ndarray, cell_m: float, origin: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Per (M, 2) point, the cluster of the grid cell under it (``grid``: labels + 1), or
    where that cell is empty, the cluster of the cells beside it; where two clusters lie
    beside it, the second (-1: none). More than two: two of them."""
    ix, iy, inside = cells_of(xy, cell_m, origin, grid.shape)
    ix, iy = np.clip(ix, 0, grid.shape[0] - 1), np.clip(iy, 0, grid.shape[1] - 1)
    own = np.where(inside, grid[ix, iy], 0).astype(np.int64)
    first, second = own - 1, np.full(len(own), -1, dtype=np.int64)
    empty = np.flatnonzero(inside & (own == 0))  # only these look beside them
    if not len(empty):
        return first, second
    w = grid.shape[1] + 2
    flat = np.pad(grid, 1).ravel()  # a ring of empty cells: no clipping at the edges
    at = (ix[empty] + 1) * w + (iy[empty] + 1)
    g = flat[at[None, :] + np.array([-w - 1, -w, -w + 1, -1, 1, w - 1, w, w + 1])[:, None]]
    hi = g.max(axis=0).astype(np.int64)
    lo = np.where(g > 0, g, np.iinfo(g.dtype).max).min(axis=0).astype(np.int64)
    first[empty] = hi - 1
    second[empty] = np.where((hi > 0) & (lo < hi), lo - 1, -1)
    return first, second


ABOVE_MIN_RISE_M = 0.3  # a person seen only above: upright, this much of the body seen
ABOVE_MIN_RINGS = 0.8  # or, nearer, two rings' returns (0.8 of a ring step apart)
ABOVE_MAX_DEPTH_M = 0.6  # and no deeper along the line of sight than a person
ABOVE_MAX_RANGE_M = 9.0  # looked for this near: farther one ring alone crosses the body


def people_above(
    xyz: np.ndarray,
    height_m: np.ndarray,
    body: np.ndarray,
    body_h: np.ndarray,
    mount: MountPose,
    cfg: PerceptionConfig,
    ring_step: float,
) -> list[Cluster]:
    """People seen only above the overhead height: clusters of the loose overhead returns
    ((3, L) vehicle frame, heights) of a person's size, upright (rising ABOVE_MIN_RISE_M, or
    nearer two rings' worth, and ABOVE_MAX_DEPTH_M deep at most: a crown's underside is
    flat and deep),
    behind something below the overhead height (``body``, (N, 3), heights ``body_h``) that
    hid what they stand on: nearer to the sensor across their bearings by OVERHANG_PAST_M
    or more than their nearest return, and high enough to hide their lowest one (above the
    line from the sensor to it, less OVERHEAD_GAP_M and a ring step at the hider's range).
    The caller leaves out those on the rows and at the map's trees."""
    sensor = (mount.x_m, mount.y_m)
    rho = np.hypot(xyz[0] - sensor[0], xyz[1] - sensor[1])
    near_enough = rho <= ABOVE_MAX_RANGE_M
    if np.count_nonzero(near_enough) < cfg.cluster_min_points or not len(body):
        return []
    xyz, rho = xyz[:, near_enough], rho[near_enough]
    hh = np.asarray(height_m, dtype=np.float64)[near_enough]
    origin = (cfg.roi_x_min_m, cfg.roi_y_min_m)
    labels = cluster_2d(xyz[:2].T, cfg.cluster_cell_m, origin, cluster_grid_shape(cfg))
    found = [
        c
        for c in describe_clusters(xyz.T, hh, labels, sensor, cfg.cluster_min_points)
        if could_be_person(c.height_m, c.width_m, cfg)
    ]
    if not found:
        return []
    k = int(labels.max()) + 1
    near, low = np.full(k, np.inf), np.full(k, np.inf)
    far, top = np.full(k, -np.inf), np.full(k, -np.inf)
    ok = labels >= 0
    np.minimum.at(near, labels[ok], rho[ok])
    np.maximum.at(far, labels[ok], rho[ok])
    np.minimum.at(low, labels[ok], hh[ok])
    np.maximum.at(top, labels[ok], hh[ok])
    bx, by = body[:, 0] - sensor[0], body[:, 1] - sensor[1]
    b_az, b_rho = np.arctan2(by, bx), np.hypot(bx, by)
    eye = mount.z_m  # the sensor over the ground, near enough for a line of sight
    out = []
    for c in found:
        lab = c.label
        rise = min(ABOVE_MIN_RISE_M, ABOVE_MIN_RINGS * ring_step * near[lab])
        if top[lab] - low[lab] < rise or far[lab] - near[lab] > ABOVE_MAX_DEPTH_M:
            continue  # no upright body: a crown's underside, leaves
        px, py = c.x_m - sensor[0], c.y_m - sensor[1]
        half = math.asin(min(1.0, c.width_m / 2.0 / max(math.hypot(px, py), 1e-6)))
        across = np.abs(wrap_pi(b_az - math.atan2(py, px))) <= half
        nearer = b_rho <= near[lab] - OVERHANG_PAST_M
        # the line to its lowest return, less a step and a ring's step at the hider's
        # range (its top return lies on the ring below that line)
        sight = eye + (low[lab] - eye) * b_rho / near[lab]
        hid = across & nearer & (body_h >= sight - OVERHEAD_GAP_M - ring_step * b_rho)
        if np.count_nonzero(hid) >= cfg.cluster_min_points:
            out.append(c)
    return out

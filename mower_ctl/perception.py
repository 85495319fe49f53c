"""LiDAR perception: mounting transform, ROI, ground removal, 2D clustering, rows vs obstacles.

Pure functions over a scan's points (the decoder's structured array or an (N, 3) array in the
sensor frame) and the vehicle pose; no I/O. The steps:

1. sensor -> vehicle frame by the configured mounting pose (x forward, y left, z up from the
   ground contact), then an optional IMU roll/pitch levelling, and optionally de-skewed to
   the pose's time with its speed and yaw rate (each point has its own firing time);
2. crop the region of interest (vehicle frame box, minimum range around the sensor);
3. ground: the lowest point of every ``ground_cell_m`` cell is a seed; a plane
   z = a x + b y + c is fitted to the seeds by least squares, rejecting seeds above it
   with a shrinking threshold (objects stand on the ground, nothing is below it). A plane in
   the vehicle frame absorbs both a slope of the terrain and the robot's own pitch and roll;
4. the points between ``ground_threshold_m`` and ``max_height_m`` above that plane are
   clustered in 2D: an occupancy grid of ``cluster_cell_m`` and 8-connected components
   (scipy.ndimage.label), so points closer than about one cell join;
5. each cluster's centre comes from its silhouette seen from the sensor: the lateral extent
   (corrected by the horizontal angular step) gives the radius, the depth of its central part
   plus that radius the centre. The visible side of a cylinder is biased toward the sensor by
   about 0.64 r when averaged; this estimate is not;
6. clusters whose centre lies within ``row_band_m`` of d = +-L/2 in the row frame are tree-row
   members (the planner's boundary field handles them); the rest are obstacles, and an
   obstacle of a person's height and width (:func:`could_be_person`) is marked as one.

:func:`zone_count` counts the non-ground points inside a polygon of the vehicle frame (the
safety stop and slow zones).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from mower_base.messages import Obstacle, Pose2D
from mower_ctl.config.lidar import MountPose, PerceptionConfig, cluster_grid_shape
from mower_ctl.geo import RowFrame, vehicle_to_world_xy, wrap_pi
from mower_ctl.rowfit import AlongFix, LaneTrunks, RowFit, fit_rows, match_along, trunk_candidates

log = logging.getLogger(__name__)

HORIZONTAL_STEP_RAD = math.radians(0.1991)  # VLP-16 at 600 rpm: one firing sequence


@dataclass(frozen=True, slots=True)
class RowGeometry:
    """The lane in ENU: +s along the row (bearing clockwise from north), rows at d = +-L/2."""

    origin_x_m: float = 0.0
    origin_y_m: float = 0.0
    bearing_deg: float = 0.0
    width_m: float = 4.0
    trunks: LaneTrunks | None = None  # the mapped trunks, for the position along the row
    # every mapped tree of the block (M, 2) ENU, other rows' too: a cluster standing on one
    # is that tree, not a person (None: the lane's rows are all there is)
    trees_enu_m: np.ndarray | None = None

    @classmethod
    def from_scenario(cls, scenario: object) -> RowGeometry:
        w = scenario.world  # type: ignore[attr-defined]
        return cls(
            float(w.row_origin_enu_m[0]),
            float(w.row_origin_enu_m[1]),
            float(w.row_bearing_deg),
            float(scenario.row.width_m),  # type: ignore[attr-defined]
            LaneTrunks.of_site(w),
        )

    @property
    def frame(self) -> RowFrame:
        """The lane's row frame (s along it, d to the left of its centre line)."""
        return RowFrame((self.origin_x_m, self.origin_y_m), self.bearing_deg)

    def to_row(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """ENU -> (s, d), arrays in and out (the geometry of :class:`mower_ctl.geo.RowFrame`)."""
        return self.frame.to_row(np.asarray(x, dtype=float), np.asarray(y, dtype=float))


@dataclass(frozen=True, slots=True)
class GroundPlane:
    """z = a x + b y + c in the vehicle frame; ``seeds`` cells supported the fit."""

    a: float
    b: float
    c: float
    seeds: int
    fallback: bool = False

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a * x + self.b * y + self.c

    @property
    def tilt_deg(self) -> float:
        return math.degrees(math.atan(math.hypot(self.a, self.b)))


@dataclass(frozen=True, slots=True)
class PerceptionResult:
    stamp_s: float
    obstacles: tuple[Obstacle, ...]  # ENU
    row_members: tuple[Obstacle, ...]  # ENU
    ground: GroundPlane
    nonground_vehicle: np.ndarray  # (M, 3) float32, vehicle frame, inside the ROI
    points_in: int  # points in the ROI
    points_ground: int
    row_fit: RowFit | None = None  # the lane's trunk rows in this scan (with a lane given)
    row_along: AlongFix | None = None  # the fit's trunks matched to the map's (rowfit.py)
    # (G, 2) float32 vehicle frame: the ground returns inside the ROI (where beams reached
    # the ground: nothing stood there; the obstacle memory's free test)
    ground_xy_vehicle: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))


# ---------------------------------------------------------------- transforms


def rotation_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): body -> parent frame."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def xyz_of(points: np.ndarray) -> np.ndarray:
    """(N, 3) float32 from a structured point array (x, y, z fields) or an (N, 3) array."""
    if points.dtype.names is not None:
        out = np.empty((len(points), 3), dtype=np.float32)
        out[:, 0] = points["x"]
        out[:, 1] = points["y"]
        out[:, 2] = points["z"]
        return out
    return np.asarray(points, dtype=np.float32).reshape(-1, 3)


def sensor_to_vehicle(
    xyz: np.ndarray, mount: MountPose, roll_rad: float = 0.0, pitch_rad: float = 0.0
) -> np.ndarray:
    """Sensor frame -> vehicle frame (then levelled by the vehicle's roll and pitch if given)."""
    xyz = np.asarray(xyz, dtype=np.float32)
    return _to_vehicle_columns(xyz[:, 0], xyz[:, 1], xyz[:, 2], mount, roll_rad, pitch_rad).T


def _to_vehicle_columns(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    mount: MountPose,
    roll_rad: float,
    pitch_rad: float,
) -> np.ndarray:
    """(3, N) float32 vehicle-frame coordinates of sensor-frame x, y, z (any strides: the
    fields of a decoded point array are read in place). One contiguous row per axis: the
    3x3 product as a matmul over N rows is slow, row by row it is a few vector passes."""
    r = rotation_zyx(
        math.radians(mount.roll_deg), math.radians(mount.pitch_deg), math.radians(mount.yaw_deg)
    )
    t = np.array([mount.x_m, mount.y_m, mount.z_m])
    if roll_rad or pitch_rad:
        lv = rotation_zyx(roll_rad, pitch_rad, 0.0)
        r, t = lv @ r, lv @ t
    r32, t32 = r.astype(np.float32), t.astype(np.float32)
    out = np.empty((3, len(x)), dtype=np.float32)
    for i in range(3):
        row = out[i]
        np.multiply(x, r32[i, 0], out=row)
        row += y * r32[i, 1]
        row += z * r32[i, 2]
        row += t32[i]
    return out


def deskew(
    xyz: np.ndarray, dt_s: np.ndarray, speed_mps: float, yaw_rate_radps: float
) -> np.ndarray:
    """Vehicle-frame points measured ``dt_s`` after the pose -> the frame of the pose.

    Constant speed and yaw rate over the scan (an arc); ``dt_s`` may be negative. Float32
    (the points' own precision: a scan spans 0.1 s, so ``dt_s`` keeps 10 ns steps).
    """
    xyz = np.asarray(xyz, dtype=np.float32)
    return _deskew_rows(np.ascontiguousarray(xyz.T), dt_s, speed_mps, yaw_rate_radps).T


def _deskew_rows(
    rows: np.ndarray, dt_s: np.ndarray, speed_mps: float, yaw_rate_radps: float
) -> np.ndarray:
    """:func:`deskew` of (3, N) float32 rows x, y, z (contiguous), into new (3, N) rows."""
    dt = np.asarray(dt_s, dtype=np.float32)
    w = np.float32(yaw_rate_radps)
    th = dt * w
    c, s = np.cos(th), np.sin(th)
    if abs(yaw_rate_radps) > 1e-6:
        fx = s / w
        fy = (np.float32(1.0) - c) / w
    else:
        fx, fy = dt, np.float32(0.5) * w * dt * dt
    v = np.float32(speed_mps)
    x, y = rows[0], rows[1]
    out = np.empty((3, rows.shape[1]), dtype=np.float32)
    out[0] = c * x - s * y + v * fx
    out[1] = s * x + c * y + v * fy
    out[2] = rows[2]
    return out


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


def _take_rows(rows: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The (3, K) columns of (3, N) ``rows`` where ``mask`` holds: the indices once, then
    one contiguous gather per row (a boolean index of an (N, 3) array is several times
    slower). The same values in the same order as ``rows.T[mask]``."""
    return rows.take(np.flatnonzero(mask), axis=1)


def roi_mask(
    xyz: np.ndarray,
    cfg: PerceptionConfig,
    mount: MountPose,
    *,
    margin_m: float = 0.0,
    min_range: bool = True,
) -> np.ndarray:
    """Points inside the region of interest (grown by ``margin_m``), beyond the minimum range."""
    x, y, g = xyz[:, 0], xyz[:, 1], margin_m
    m = (x >= cfg.roi_x_min_m - g) & (x <= cfg.roi_x_max_m + g)
    m &= (y >= cfg.roi_y_min_m - g) & (y <= cfg.roi_y_max_m + g)
    if min_range:
        m &= (x - mount.x_m) ** 2 + (y - mount.y_m) ** 2 >= cfg.min_range_m**2
    return m


# ---------------------------------------------------------------- ground


@functools.cache
def _shrinking_thresholds(final_m: float, iterations: int) -> tuple[float, ...]:
    """The seed residual thresholds of the ground fit: 1 m down to ``final_m``, geometrically."""
    return tuple(float(t) for t in np.geomspace(1.0, final_m, iterations))


def fit_ground(xyz: np.ndarray, cfg: PerceptionConfig) -> GroundPlane:
    """Lowest point per cell, then a least-squares plane with shrinking outlier rejection."""
    if len(xyz) < 3:
        return GroundPlane(0.0, 0.0, 0.0, 0, fallback=True)
    cell = cfg.ground_cell_m
    ix = np.floor((xyz[:, 0] - cfg.roi_x_min_m) / cell).astype(np.int64)
    iy = np.floor((xyz[:, 1] - cfg.roi_y_min_m) / cell).astype(np.int64)
    ny = int(math.ceil((cfg.roi_y_max_m - cfg.roi_y_min_m) / cell)) + 1
    key = ix * ny + iy
    z = xyz[:, 2]
    ncell = int(key.max()) + 1
    zmin = np.full(ncell, np.inf, dtype=np.float32)
    np.minimum.at(zmin, key, z)
    # one seed per cell: its lowest point (ties: the first), in the order of the cells
    at = np.flatnonzero(z == zmin[key])
    first = np.full(ncell, len(z), dtype=np.int64)
    np.minimum.at(first, key[at], at)
    seeds = xyz[first[first < len(z)]].astype(np.float64)
    if len(seeds) < 3:
        return GroundPlane(0.0, 0.0, 0.0, len(seeds), fallback=True)
    a = np.column_stack([seeds[:, 0], seeds[:, 1], np.ones(len(seeds))])
    zs = seeds[:, 2]
    use = np.ones(len(seeds), dtype=bool)
    coef = np.array([0.0, 0.0, float(np.median(zs))])
    thresholds = _shrinking_thresholds(cfg.ground_outlier_m, cfg.ground_iterations)
    # start from the robust level (median seed height) and shrink toward the fine threshold
    for thr in thresholds:
        res = zs - a @ coef
        use = (res < thr) & (res > -max(thr, 0.3))
        if np.count_nonzero(use) < 3:
            break
        coef, *_ = np.linalg.lstsq(a[use], zs[use], rcond=None)
    plane = GroundPlane(float(coef[0]), float(coef[1]), float(coef[2]), int(np.count_nonzero(use)))
    if plane.tilt_deg > cfg.max_ground_tilt_deg or plane.seeds < 3:
        log.debug("ground fit rejected (tilt %.1f deg, %d seeds)", plane.tilt_deg, plane.seeds)
        return GroundPlane(0.0, 0.0, 0.0, plane.seeds, fallback=True)
    return plane


# ---------------------------------------------------------------- clustering


@dataclass(frozen=True, slots=True)
class Cluster:
    """A cluster in the vehicle frame."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float
    points: int
    width_m: float  # across the line of sight, for the person test: with what stands on it
    label: int  # its label in the labels it was described from


def cluster_2d(
    xy: np.ndarray, cell_m: float, origin: tuple[float, float], shape: tuple[int, int]
) -> np.ndarray:
    """Labels (0..k-1, or -1) of 8-connected occupied grid cells for (N, 2) points."""
    return cluster_cells(xy, cell_m, origin, shape)[0]


def cluster_cells(
    xy: np.ndarray, cell_m: float, origin: tuple[float, float], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cluster_2d`'s labels, and its grid of labels + 1 (0: an empty cell)."""
    if len(xy) == 0:
        return np.empty(0, dtype=np.int64), np.zeros(shape, dtype=np.int32)
    ix, iy, inside = _cells_of(xy, cell_m, origin, shape)
    grid = np.zeros(shape, dtype=bool)
    grid[ix[inside], iy[inside]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    out = np.full(len(xy), -1, dtype=np.int64)
    out[inside] = lab[ix[inside], iy[inside]] - 1
    return out, lab


def _cells_of(
    xy: np.ndarray, cell_m: float, origin: tuple[float, float], shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ix = np.floor((xy[:, 0] - origin[0]) / cell_m).astype(np.int64)
    iy = np.floor((xy[:, 1] - origin[1]) / cell_m).astype(np.int64)
    return ix, iy, (ix >= 0) & (ix < shape[0]) & (iy >= 0) & (iy < shape[1])


VLP16_RING_STEP_DEG = 2.0  # without the rings' elevations: the VLP-16's


def ring_step_rad(ring_elevation_deg: tuple[float, ...]) -> float:
    """The largest step between neighbouring rings' elevations (radians)."""
    if len(ring_elevation_deg) < 2:
        return math.radians(VLP16_RING_STEP_DEG)
    return math.radians(float(np.diff(np.sort(np.asarray(ring_elevation_deg, float))).max()))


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


def describe_clusters(
    xyz: np.ndarray,
    height: np.ndarray,
    labels: np.ndarray,
    sensor_xy: tuple[float, float],
    min_points: int,
    above: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> list[Cluster]:
    """Centre, radius, height and size of every labelled cluster (silhouette estimate).
    ``above``: the labels, heights and (M, 2) places of returns that stand on the clusters
    above the overhead height (:func:`reach_up`): they add to a cluster's height, its count
    of points and the width the person test reads, not to its place or radius (what the
    vehicle can meet)."""
    ok = labels >= 0
    if not np.any(ok):
        return []
    lab = labels[ok]
    p = xyz[ok, :2].astype(np.float64) - np.asarray(sensor_xy)
    h = height[ok].astype(np.float64)  # ufunc.at is fast only with matching dtypes
    k = int(lab.max()) + 1
    cnt = np.bincount(lab, minlength=k)
    sx = np.bincount(lab, p[:, 0], k)
    sy = np.bincount(lab, p[:, 1], k)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux, uy = sx / cnt, sy / cnt
        norm = np.hypot(ux, uy)
        ux, uy = ux / norm, uy / norm
    ux, uy = np.nan_to_num(ux, nan=1.0), np.nan_to_num(uy)
    depth = p[:, 0] * ux[lab] + p[:, 1] * uy[lab]
    lat = -p[:, 0] * uy[lab] + p[:, 1] * ux[lab]
    lmin = np.full(k, np.inf)
    lmax = np.full(k, -np.inf)
    dmin = np.full(k, np.inf)
    hmax = np.zeros(k)
    np.minimum.at(lmin, lab, lat)
    np.maximum.at(lmax, lab, lat)
    np.minimum.at(dmin, lab, depth)
    np.maximum.at(hmax, lab, h)
    width = (lmax - lmin) + HORIZONTAL_STEP_RAD * np.maximum(dmin, 0.0)
    radius = np.maximum(width / 2.0, 0.02)
    total, seen_width = cnt, 2.0 * radius
    if above is not None and len(above[0]):
        alab = above[0]
        np.maximum.at(hmax, alab, above[1].astype(np.float64))
        total = cnt + np.bincount(alab, minlength=k)[:k]
        q = above[2].astype(np.float64) - np.asarray(sensor_xy)
        alat = -q[:, 0] * uy[alab] + q[:, 1] * ux[alab]
        wmin, wmax = lmin.copy(), lmax.copy()
        np.minimum.at(wmin, alab, alat)
        np.maximum.at(wmax, alab, alat)
        wide = (wmax - wmin) + HORIZONTAL_STEP_RAD * np.maximum(dmin, 0.0)
        seen_width = np.maximum(seen_width, wide)
    lmid = (lmax + lmin) / 2.0
    central = np.abs(lat - lmid[lab]) <= 0.35 * radius[lab]
    ccnt = np.bincount(lab[central], minlength=k)
    cdep = np.bincount(lab[central], depth[central], k)
    with np.errstate(invalid="ignore", divide="ignore"):
        front = np.where(ccnt > 0, cdep / np.maximum(ccnt, 1), dmin)
    centre_depth = front + radius
    cx = sensor_xy[0] + ux * centre_depth - uy * lmid
    cy = sensor_xy[1] + uy * centre_depth + ux * lmid
    keep = np.flatnonzero(total >= min_points)
    return [
        Cluster(
            float(cx[i]), float(cy[i]), float(radius[i]), float(hmax[i]), int(total[i]),
            float(seen_width[i]), int(i),
        )  # fmt: skip
        for i in keep
    ]


def could_be_person(height_m: float, width_m: float, cfg: PerceptionConfig) -> bool:
    """A cluster of a person's size: height and width within the configured bounds."""
    return (
        cfg.person_min_height_m <= height_m <= cfg.person_max_height_m
        and cfg.person_min_width_m <= width_m <= cfg.person_max_width_m
    )


# ---------------------------------------------------------------- the pipeline


def perceive(
    points: np.ndarray,
    pose: Pose2D,
    mount: MountPose,
    cfg: PerceptionConfig,
    rows: RowGeometry | None = None,
    *,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    stamp_s: float | None = None,
    scan_stamp_s: float | None = None,
    ring_elevation_deg: tuple[float, ...] = (),
) -> PerceptionResult:
    """Obstacles and row members (ENU) of one scan seen from ``pose``.

    With ``scan_stamp_s`` (the host time of the points' ``time_s`` = 0, i.e. ``Scan.stamp_s``)
    the points are de-skewed to ``pose.stamp_s`` using the pose's speed and yaw rate: at
    mowing speed the robot moves several centimetres during one revolution.
    ``ring_elevation_deg`` (``Scan.ring_elevation_deg``): which rings rise, for
    :func:`overhanging` (without it a ring's missing return never shows free space).
    """
    # the points as (3, N) rows x, y, z until the ROI is cut (xyz: their (N, 3) view)
    if points.dtype.names is not None:  # the decoder's fields, read in place
        fields = points["x"], points["y"], points["z"]
    else:
        sensor = xyz_of(points)
        fields = sensor[:, 0], sensor[:, 1], sensor[:, 2]
    rows_xyz = _to_vehicle_columns(*fields, mount, roll_rad, pitch_rad)
    # crowns' and branches' undersides (heights above the vehicle's own ground for the test;
    # the gate holds again above the fitted ground below)
    gate = overhang_gate_m(cfg)
    hangs = overhanging(points, rows_xyz[2], ring_elevation_deg, gate)
    moving = (
        math.isfinite(pose.speed_mps)
        and math.isfinite(pose.yaw_rate_radps)
        and (pose.speed_mps != 0.0 or pose.yaw_rate_radps != 0.0)
    )
    if (
        scan_stamp_s is not None
        and moving
        and points.dtype.names
        and "time_s" in points.dtype.names
    ):
        dt = (scan_stamp_s - pose.stamp_s) + points["time_s"]
        # only points that de-skewing can bring into the region of interest: it moves a
        # point by at most |v| |dt| plus the arc |yaw rate| |dt| of its range
        dt_max = float(np.max(np.abs(dt))) if len(dt) else 0.0
        reach = math.hypot(
            max(abs(cfg.roi_x_min_m), cfg.roi_x_max_m), max(-cfg.roi_y_min_m, cfg.roi_y_max_m)
        )
        margin = dt_max * (abs(pose.speed_mps) + abs(pose.yaw_rate_radps) * (reach + 1.0))
        near = roi_mask(rows_xyz.T, cfg, mount, margin_m=margin + 0.01, min_range=False)
        idx = np.flatnonzero(near)
        rows_xyz = _deskew_rows(
            rows_xyz.take(idx, axis=1), dt.take(idx), pose.speed_mps, pose.yaw_rate_radps
        )
        hangs = hangs.take(idx) if hangs is not None else None
    roi = np.flatnonzero(roi_mask(rows_xyz.T, cfg, mount))
    rows_xyz = rows_xyz.take(roi, axis=1)
    hangs = hangs.take(roi) if hangs is not None else None
    xyz = rows_xyz.T
    ground = fit_ground(xyz, cfg)
    h = xyz[:, 2] - ground.height(xyz[:, 0], xyz[:, 1])
    on_ground = ~(h > cfg.ground_threshold_m)  # the ground returns (points_ground, the free test)
    above = (h > cfg.ground_threshold_m) & (h < cfg.max_height_m)
    if hangs is not None:  # the gate again, now above the fitted ground
        above &= ~(hangs & (h >= gate))
    # what the vehicle can meet: below the overhead height, square to the fitted ground
    # (the rest passes over it)
    body = above
    if cfg.overhead_m > 0:
        body = above & (h < cfg.overhead_m * math.hypot(1.0, ground.a, ground.b))
    ng = _take_rows(rows_xyz, body).T
    hn = h[body]
    origin = (cfg.roi_x_min_m, cfg.roi_y_min_m)
    labels, grid = cluster_cells(ng[:, :2], cfg.cluster_cell_m, origin, cluster_grid_shape(cfg))
    step = ring_step_rad(ring_elevation_deg)
    stands, loose = _over_the_clusters(
        rows_xyz, h, above & ~body, labels, hn, grid, origin, mount, cfg, step
    )
    clusters = describe_clusters(
        ng, hn, labels, (mount.x_m, mount.y_m), cfg.cluster_min_points, stands
    )
    obstacles: list[Obstacle] = []
    members: list[Obstacle] = []
    fit: RowFit | None = None
    along: AlongFix | None = None
    if clusters:
        cxy = np.array([(c.x_m, c.y_m) for c in clusters])
        wxy = vehicle_to_world_xy(cxy, pose)
        radius = np.array([c.radius_m for c in clusters])
        sized = np.array([could_be_person(c.height_m, c.width_m, cfg) for c in clusters])
        if rows is not None:
            fit = (
                _fit_lane(cxy, wxy, radius, sized, pose, rows, cfg) if cfg.row_fit.enabled else None
            )
            if fit is not None and rows.trunks is not None and cfg.row_fit.along_from_map:
                s_prior, _ = rows.frame.to_row(pose.x_m, pose.y_m)
                along = match_along(fit, float(s_prior), rows.trunks, cfg.row_fit)
            on_row, on_tree = _on_rows(cxy, wxy, sized, fit, rows, cfg)
        else:
            on_row = on_tree = np.zeros(len(clusters), dtype=bool)
        people = sized & ~on_row & ~on_tree
        for c, (wx, wy), row, person in zip(clusters, wxy, on_row, people, strict=True):
            ob = Obstacle(
                float(wx), float(wy), c.radius_m, c.height_m, c.points, "enu", bool(person)
            )
            (members if row else obstacles).append(ob)
    if loose is not None:  # people seen only above the overhead height
        obstacles += _people_above(*loose, ng, hn, pose, mount, cfg, rows, fit, step)
    return PerceptionResult(
        stamp_s=pose.stamp_s if stamp_s is None else stamp_s,
        obstacles=tuple(obstacles),
        row_members=tuple(members),
        ground=ground,
        nonground_vehicle=ng,
        points_in=len(xyz),
        points_ground=int(np.count_nonzero(on_ground)),
        row_fit=fit,
        row_along=along,
        ground_xy_vehicle=xyz[on_ground, :2],
    )


def _on_rows(
    cxy: np.ndarray, wxy: np.ndarray, sized: np.ndarray, fit: RowFit | None,
    rows: RowGeometry, cfg: PerceptionConfig,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(on_row, on_tree): clusters (vehicle ``cxy``, ENU ``wxy``) on the lane's trunk lines
    (but a person's size, ``sized``, away from the map's trees there is none), and those at
    a mapped tree beyond them. Laterally where the fit's trunks put them, whatever the
    pose's error; without a fit, by the pose."""
    if fit is not None:
        sn, cs = math.sin(fit.heading_rad), math.cos(fit.heading_rad)
        d = fit.lateral_m + cxy[:, 0] * sn + cxy[:, 1] * cs
    else:
        d = rows.to_row(wxy[:, 0], wxy[:, 1])[1]
    on_row = np.abs(np.abs(d) - rows.width_m / 2.0) <= cfg.row_band_m
    if rows.trunks is not None:  # on a trunk line but where the map has no tree
        on_row &= ~_person_off_trunks(sized, wxy, d, rows, cfg)
    return on_row, other_rows_tree(wxy, d, rows, cfg)


def _over_the_clusters(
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
    olab, second = _cell_labels(grid, oxy[:2].T, cfg.cluster_cell_m, origin)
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


def _cell_labels(
    grid: np.ndarray, xy: np.ndarray, cell_m: float, origin: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Per (M, 2) point, the cluster of the grid cell under it (``grid``: labels + 1), or
    where that cell is empty, the cluster of the cells beside it; where two clusters lie
    beside it, the second (-1: none). More than two: two of them."""
    ix, iy, inside = _cells_of(xy, cell_m, origin, grid.shape)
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


def _people_above(
    xyz: np.ndarray,
    height_m: np.ndarray,
    body: np.ndarray,
    body_h: np.ndarray,
    pose: Pose2D,
    mount: MountPose,
    cfg: PerceptionConfig,
    rows: RowGeometry | None,
    fit: RowFit | None,
    ring_step: float,
) -> list[Obstacle]:
    """People seen only above the overhead height: clusters of the loose overhead returns
    ((3, L) vehicle frame, heights) of a person's size, upright (rising ABOVE_MIN_RISE_M, or
    nearer two rings' worth, and ABOVE_MAX_DEPTH_M deep at most: a crown's underside is
    flat and deep), off the rows and the map's trees,
    behind something below the overhead height (``body``, (N, 3), heights ``body_h``) that
    hid what they stand on: nearer to the sensor across their bearings by OVERHANG_PAST_M
    or more than their nearest return, and high enough to hide their lowest one (above the
    line from the sensor to it, less OVERHEAD_GAP_M and a ring step at the hider's range).
    Marked as people and kept by the
    obstacle memory; they add no points to a zone."""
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
    if not out:
        return []
    cxy = np.array([(c.x_m, c.y_m) for c in out])
    wxy = vehicle_to_world_xy(cxy, pose)
    if rows is not None:
        on_row, on_tree = _on_rows(cxy, wxy, np.ones(len(out), dtype=bool), fit, rows, cfg)
        off = ~on_row & ~on_tree
    else:
        off = np.ones(len(out), dtype=bool)
    return [
        Obstacle(float(wx), float(wy), c.radius_m, c.height_m, c.points, "enu", True)
        for c, (wx, wy), keep in zip(out, wxy, off, strict=True)
        if keep
    ]


def other_rows_tree(
    wxy: np.ndarray, d: np.ndarray, rows: RowGeometry, cfg: PerceptionConfig
) -> np.ndarray:
    """(N,) bool: a cluster beyond the lane's trunk lines (``d``, lateral in the lane, by
    more than ``row_band_m``) whose centre (ENU, by the pose) lies within ``row_band_m`` of a
    tree of the block's map: that tree, seen across the lane or at a headland, not a person.
    Inside the lane's trunk lines the lane's own rules hold."""
    beyond = np.abs(d) > rows.width_m / 2.0 + cfg.row_band_m
    out = np.zeros(len(wxy), dtype=bool)
    if rows.trees_enu_m is None or not len(rows.trees_enu_m) or not beyond.any():
        return out
    trees, r = rows.trees_enu_m, cfg.row_band_m
    lo, hi = wxy.min(axis=0) - r, wxy.max(axis=0) + r  # the trees near the clusters first
    near = trees[np.all((trees >= lo) & (trees <= hi), axis=1)]
    if len(near):
        d2 = ((wxy[:, None, :] - near[None, :, :]) ** 2).sum(axis=2)
        out = beyond & (d2.min(axis=1) <= r * r)
    return out


def _at_lane_tree(wxy: np.ndarray, rows: RowGeometry, within_m: float) -> np.ndarray:
    """(N,) bool: within ``within_m`` of a mapped tree of the lane's two rows (by the pose)."""
    t = rows.trunks
    assert t is not None
    s, d = rows.to_row(wxy[:, 0], wxy[:, 1])
    half = rows.width_m / 2.0
    out = np.zeros(len(wxy), dtype=bool)
    for line, d_line in ((t.left_s_m, half), (t.right_s_m, -half)):
        if len(line):
            ds = np.abs(s[:, None] - line[None, :]).min(axis=1)
            out |= np.hypot(ds, d - d_line) <= within_m
    return out


def _person_off_trunks(
    sized: np.ndarray, wxy: np.ndarray, d: np.ndarray, rows: RowGeometry,
    cfg: PerceptionConfig,
) -> np.ndarray:  # fmt: skip
    """(N,) bool: a cluster of a person's size (``sized``) on a trunk line, farther along the
    row than ``person_off_trunk_m`` from every tree the map has on that side (a person
    standing in the line between two trees, or where a tree is missing, is no trunk)."""
    out = np.zeros(len(sized), dtype=bool)
    trunks = rows.trunks
    assert trunks is not None
    s, _ = rows.to_row(wxy[:, 0], wxy[:, 1])
    for i in np.flatnonzero(sized):
        line = trunks.left_s_m if d[i] > 0.0 else trunks.right_s_m
        out[i] = not len(line) or float(np.min(np.abs(line - s[i]))) > cfg.person_off_trunk_m
    return out


def _fit_lane(
    cxy: np.ndarray, wxy: np.ndarray, radius: np.ndarray, sized: np.ndarray, pose: Pose2D,
    rows: RowGeometry, cfg: PerceptionConfig,
) -> RowFit | None:  # fmt: skip
    """The lane's two trunk rows fitted to this scan's narrow clusters (rowfit.py). A
    cluster of a person's size is left out, unless it stands at one of the lane's mapped
    trees (a trunk near the sensor: its top beams stop below 2.2 m, so it looks a person's
    height; in a short row every trunk is that near)."""
    person = sized
    if person.any() and rows.trunks is not None:
        person = sized & ~_at_lane_tree(wxy, rows, cfg.person_off_trunk_m)
    prior = wrap_pi(pose.yaw_rad - rows.frame.yaw_rad)
    trunks = trunk_candidates(cxy, radius, person, cfg.row_fit)
    return fit_rows(trunks, rows.width_m, prior, cfg.row_fit)


# ---------------------------------------------------------------- zones


def points_in_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(N,) bool: even-odd rule, vectorized over points (a loop over the few edges)."""
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    x = np.asarray(xy[:, 0], dtype=np.float64)
    y = np.asarray(xy[:, 1], dtype=np.float64)
    inside = np.zeros(len(x), dtype=bool)
    if len(poly) < 3:
        return inside
    x0, y0 = poly[-1]
    for x1, y1 in poly:
        crosses = (y1 > y) != (y0 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = x1 + (y - y1) * (x0 - x1) / (y0 - y1)
        inside ^= crosses & (x < xi)
        x0, y0 = x1, y1
    return inside


def zone_count(result_or_points: PerceptionResult | np.ndarray, polygon: np.ndarray) -> int:
    """How many non-ground points lie inside ``polygon`` (vehicle frame, (K, 2) vertices)."""
    pts = (
        result_or_points.nonground_vehicle
        if isinstance(result_or_points, PerceptionResult)
        else np.asarray(result_or_points)
    )
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0 or len(poly) < 3:
        return 0
    (x0, y0), (x1, y1) = poly.min(axis=0), poly.max(axis=0)
    x, y = pts[:, 0], pts[:, 1]
    near = pts[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1), :2]  # the polygon's box first
    return int(np.count_nonzero(points_in_polygon(near, poly))) if len(near) else 0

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
safety stop and slow zones). The clusters themselves are mower_ctl/clusters.py's; what hangs
or stands above the vehicle's top (crowns, people seen only above) mower_ctl/overhead.py's.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from mower_base.messages import Obstacle, Pose2D
from mower_ctl.clusters import (
    Cluster,
    cluster_cells,
    could_be_person,
    describe_clusters,
    ring_step_rad,
)
from mower_ctl.config.lidar import MountPose, PerceptionConfig, cluster_grid_shape
from mower_ctl.geo import RowFrame, vehicle_to_world_xy, wrap_pi
from mower_ctl.overhead import over_the_clusters, overhang_gate_m, overhanging, people_above
from mower_ctl.rowfit import AlongFix, LaneTrunks, RowFit, fit_rows, match_along, trunk_candidates

log = logging.getLogger(__name__)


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
    stands, loose = over_the_clusters(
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
        seen = people_above(*loose, ng, hn, mount, cfg, step)
        obstacles += _people_off_rows(seen, pose, cfg, rows, fit)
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


def _people_off_rows(
    found: list[Cluster], pose: Pose2D, cfg: PerceptionConfig, rows: RowGeometry | None,
    fit: RowFit | None,
) -> list[Obstacle]:  # fmt: skip
    """People seen only above (overhead.people_above) that are off the rows and the map's
    trees, as obstacles marked as people: the obstacle memory keeps them; they add no points
    to a zone."""
    if not found:
        return []
    cxy = np.array([(c.x_m, c.y_m) for c in found])
    wxy = vehicle_to_world_xy(cxy, pose)
    if rows is not None:
        on_row, on_tree = _on_rows(cxy, wxy, np.ones(len(found), dtype=bool), fit, rows, cfg)
        off = ~on_row & ~on_tree
    else:
        off = np.ones(len(found), dtype=bool)
    return [
        Obstacle(float(wx), float(wy), c.radius_m, c.height_m, c.points, "enu", True)
        for c, (wx, wy), keep in zip(found, wxy, off, strict=True)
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

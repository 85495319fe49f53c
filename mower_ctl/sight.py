"""The sight stage: a scan -> whether it sees, what is on the lane, the obstacle memory.

A scan that proves it sees (its lower rings' returns, mower_ctl/visibility.py, then the
ground fit) refreshes the LiDAR for the supervisor; one that does not counts as no scan
(``lidar_blind``); a scan of a flooded link is late data and is not looked at. Perception
(perception.py) finds the obstacles; the memory (obstacles.py) keeps them across scans in the
row frame; the intrusion monitor (safety.py) watches what moves in. A position jump of the
filter moves what was mapped with the old position (``Localized.reset_shift_row_m``).
Perception also fits the lane's two trunk rows (rowfit.py): the fit goes out on
``Seen.row_fit`` for the next tick's pose stage.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from mower_base.messages import Pose2D, Scan
from mower_ctl.config import Config
from mower_ctl.config.lidar import seen_whole_from_m
from mower_ctl.control import corridor_polygon
from mower_ctl.frame import Localized, ScanOutcome, Seen
from mower_ctl.geo import RowFrame, enu_to_vehicle_xy
from mower_ctl.obstacles import ObstacleMemory, rays_crossing
from mower_ctl.perception import (
    PerceptionResult,
    RowGeometry,
    perceive,
    points_in_polygon,
    zone_count,
)
from mower_ctl.rowfit import RowMeasurement
from mower_ctl.safety import IntrusionMonitor
from mower_ctl.visibility import scan_visibility

log = logging.getLogger(__name__)


def zone_polygon(z, path_vehicle: np.ndarray | None) -> np.ndarray:
    """A safety zone (vehicle frame): the band the vehicle will sweep along its planned path
    from ``x_min_m`` to ``x_max_m`` ahead; straight ahead when there is no plan."""
    if path_vehicle is None:
        return np.array(z.polygon())
    return corridor_polygon(path_vehicle, z.x_min_m, z.x_max_m, z.half_width_m)


_NO_MEMBERS = np.zeros((0, 2))
_RIM = np.column_stack(
    [np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
     np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))]
)  # fmt: skip


class Sight:
    def __init__(self, cfg: Config, rows: RowFrame, row_geometry: RowGeometry):
        self.cfg = cfg
        self.rows = rows
        self.row_geometry = row_geometry
        self.memory = ObstacleMemory(cfg.perception.memory)
        lidar = cfg.lidar
        self._whole_from_m = seen_whole_from_m(
            lidar.model, lidar.mount, cfg.perception.ground_threshold_m
        )
        self.intrusion = IntrusionMonitor(cfg.safety)
        self.scans_blind = 0
        self._blind_reason = ""
        self._lidar_last_s: float | None = None
        self._blind_last_s: float | None = None
        self._sd, self._radii = self.memory.arrays()
        self._row_fit: RowMeasurement | None = None  # this tick's
        self._members = _NO_MEMBERS  # this scan's row members, ENU

    def use_rows(self, rows: RowFrame, row_geometry: RowGeometry) -> None:
        """Another lane's frame (a block's next pass): the memory re-expressed in it."""
        for it in self.memory.items:
            x, y = self.rows.to_enu(it.s_m, it.d_m)
            it.s_m, it.d_m = rows.to_row(x, y)
        self.rows, self.row_geometry = rows, row_geometry
        self.memory_changed()

    def memory_changed(self) -> None:
        """Take the memory's arrays anew (after it changed: a scan, a shift)."""
        self._sd, self._radii = self.memory.arrays()

    def update(
        self,
        scan: Scan | None,
        flooded: bool,
        loc: Localized,
        path_vehicle: np.ndarray | None,
        now: float,
    ) -> Seen:
        """``path_vehicle``: the path the safety zones follow (navigate.zone_path: the last
        rollout while running or paused, else None: straight ahead)."""
        if loc.reset_shift_row_m is not None:
            self._follow_reset(loc)
        self._row_fit = None
        self._members = _NO_MEMBERS
        outcome, zones, count = self._look(scan, flooded, loc, path_vehicle, now)
        return Seen(
            scan_stamp_s=scan.stamp_s if scan is not None else None,
            outcome=outcome,
            blind_reason=self._blind_reason,
            lidar_last_s=self._lidar_last_s,
            lidar_blind_last_s=self._blind_last_s,
            zone_points=zones,
            obstacles_now=count,
            obstacles_sd=self._sd,
            radii_m=self._radii,
            persons=self.memory.persons(now, self.cfg.safety.person_memory_s),
            intrusion=self.intrusion.active,
            row_fit=self._row_fit,
            row_members_enu_m=self._members,
        )

    def _follow_reset(self, loc: Localized) -> None:
        ds, dd = loc.reset_shift_row_m
        self.memory.shift(ds, dd)
        self.memory_changed()
        self.intrusion.shift(*loc.reset_shift_enu_m)

    def _look(
        self,
        scan: Scan | None,
        flooded: bool,
        loc: Localized,
        path_vehicle: np.ndarray | None,
        now: float,
    ) -> tuple[ScanOutcome, tuple[int, int] | None, int]:
        if scan is None:
            return ScanOutcome.NONE, None, 0
        if flooded:  # late data from a backlog: no scan ('lidar_flooded')
            return ScanOutcome.FLOODED, None, 0
        lidar, pose = self.cfg.lidar, loc.pose
        vis = scan_visibility(scan, lidar.mount, lidar.min_range_m, self.cfg.perception)
        if not vis.sees:
            self._blind(scan, vis.reason)
            return ScanOutcome.BLIND, None, 0
        if not math.isfinite(pose.sigma_xy_m):
            self._sees(scan)  # perception waits for a pose
            return ScanOutcome.NO_POSE, None, 0
        res = perceive(
            scan.points,
            pose,
            lidar.mount,
            self.cfg.perception,
            self.row_geometry,
            roll_rad=loc.roll_pitch_rad[0],
            pitch_rad=loc.roll_pitch_rad[1],
            scan_stamp_s=scan.stamp_s,
            ring_elevation_deg=scan.ring_elevation_deg,
        )
        if res.ground.fallback:
            self._blind(scan, f"no ground plane ({res.ground.seeds} ground seeds)")
            return ScanOutcome.BLIND, None, 0
        self._sees(scan)
        if res.row_fit is not None:
            self._row_fit = RowMeasurement(
                res.row_fit, self.row_geometry.frame, pose.stamp_s, res.row_along
            )
        safety = self.cfg.safety
        stop_poly = zone_polygon(safety.stop_zone, path_vehicle)
        slow_poly = zone_polygon(safety.slow_zone, path_vehicle)
        stop, slow = zone_count(res, stop_poly), zone_count(res, slow_poly)
        world = [(o.x_m, o.y_m) for o in res.obstacles]
        trunks = [(o.x_m, o.y_m) for o in res.row_members]
        local = _to_vehicle(world, pose)
        self.intrusion.update(world, local, trunks)
        if res.obstacles:
            sd = self.rows.to_row_array(np.array(world))
            radii = np.array([o.radius_m for o in res.obstacles])
        else:
            sd, radii = np.zeros((0, 2)), np.zeros(0)
        persons = np.array([o.could_be_person for o in res.obstacles], dtype=bool)
        if res.row_members:
            self._members = np.array([(o.x_m, o.y_m) for o in res.row_members])
        robot_sd = self.rows.to_row(pose.x_m, pose.y_m)
        heights = np.array([o.height_m for o in res.obstacles], dtype=float)
        free = self._seen_free(res, pose, robot_sd, now)
        partial = self._partial(local, radii)
        self.memory.update(
            sd, radii, now, persons, heights=heights, free=free, robot_sd=robot_sd, partial=partial
        )
        self.memory_changed()
        # what is remembered but not in this scan (below the lowest beam, hidden) occupies a
        # zone its disc reaches into: as many points as make the zone occupied
        unseen = self.memory.unseen(now)
        if unseen.any():
            stop += safety.stop_zone.min_points * self.unseen_in(stop_poly, pose, unseen)
            slow += safety.slow_zone.min_points * self.unseen_in(slow_poly, pose, unseen)
        return ScanOutcome.PERCEIVED, (stop, slow), len(res.obstacles)

    def _partial(self, local: list[tuple[float, float]], radii: np.ndarray) -> np.ndarray:
        """Per detection (``local``: vehicle frame): its near face nearer the sensor than an
        obstacle is seen whole from (config/lidar.seen_whole_from_m): this scan saw it in
        part (obstacles.py). A NaN place counts as whole, as every view did before."""
        if not local:
            return np.zeros(0, dtype=bool)
        m = self.cfg.lidar.mount
        xy = np.asarray(local, dtype=float)
        near_face_m = np.hypot(xy[:, 0] - m.x_m, xy[:, 1] - m.y_m) - radii
        return near_face_m < self._whole_from_m

    def unseen_in(self, polygon: np.ndarray, pose: Pose2D, unseen: np.ndarray) -> bool:
        """Whether a remembered obstacle marked in ``unseen`` reaches into ``polygon``
        (vehicle frame): its centre or a point of its rim inside."""
        local = enu_to_vehicle_xy(
            self.rows.to_enu_array(self._sd[unseen]), pose.x_m, pose.y_m, pose.yaw_rad
        )
        rim = local[:, None, :] + self._radii[unseen][:, None, None] * _RIM[None, :, :]
        pts = np.vstack([local, rim.reshape(-1, 2)])
        return bool(points_in_polygon(pts, polygon).any())

    def _seen_free(
        self, res: PerceptionResult, pose: Pose2D, robot_sd: tuple[float, float], now: float
    ) -> np.ndarray:
        """Per remembered obstacle, in the memory's own order: this scan shows its place free
        (obstacles.py): ground returns inside it, or, once it has missed scans for
        ``free_view_after_s`` and never was a person, rays that crossed its place below its
        top and met nothing.
        Only those within the hold range are looked at: time forgets the others. Taken
        from the memory itself, not the cached arrays, so the marks line up with its items
        by construction."""
        mc = self.cfg.perception.memory
        sd, radii = self.memory.arrays()
        out = np.zeros(len(sd), dtype=bool)
        if not len(sd):
            return out
        near = np.flatnonzero(
            np.hypot(sd[:, 0] - robot_sd[0], sd[:, 1] - robot_sd[1]) <= mc.hold_range_m
        )
        if not len(near):
            return out
        local = enu_to_vehicle_xy(
            self.rows.to_enu_array(sd[near]), pose.x_m, pose.y_m, pose.yaw_rad
        )
        ground_xy = res.ground_xy_vehicle
        # never for what could be a person: one who lay down is below the beams there
        missed = now - self.memory.last_seen() >= mc.free_view_after_s
        missed &= ~self.memory.ever_persons()
        tops = self.memory.heights()
        returns = None  # this scan's returns as the look-through reads them, once
        for k, (x, y), r in zip(near, local, radii[near], strict=True):
            if _ground_inside(ground_xy, x, y, r, mc.free_min_points):
                out[k] = True
            elif missed[k]:
                returns = returns or self._returns(res)
                out[k] = self._looked_through(returns, x, y, r, tops[k])
        return out

    def _returns(self, res: PerceptionResult):
        """The scan's returns (vehicle frame xy, heights above its ground) for the
        look-through, the non-ground ones apart, and the sensor's height there."""
        mount = self.cfg.lidar.mount
        ng = res.nonground_vehicle.astype(float)
        ng_h = ng[:, 2] - res.ground.height(ng[:, 0], ng[:, 1])
        g = res.ground_xy_vehicle.astype(float).reshape(-1, 2)
        pts = np.vstack([g, ng[:, :2]])
        heights = np.concatenate([np.zeros(len(g)), ng_h])
        sensor_h = mount.z_m - float(res.ground.height(mount.x_m, mount.y_m))
        return ng, ng_h, pts, heights, sensor_h

    def _looked_through(self, returns, x: float, y: float, r: float, top: float) -> bool:
        """Whether this scan's beams crossed the disc (vehicle frame) below ``top`` (less the
        margin) and met nothing in it: it would have been seen there."""
        mc, mount = self.cfg.perception.memory, self.cfg.lidar.mount
        floor, ceiling = self.cfg.perception.ground_threshold_m, top - mc.free_view_margin_m
        if ceiling <= floor:
            return False
        ng, ng_h, pts, heights, sensor_h = returns
        if np.any((np.hypot(ng[:, 0] - x, ng[:, 1] - y) <= r) & (ng_h <= top)):
            return False  # returns where it stood
        crossed = rays_crossing(
            pts, heights, (mount.x_m, mount.y_m), sensor_h, (x, y), r, floor, ceiling
        )
        return crossed >= mc.free_min_rays

    def _sees(self, scan: Scan) -> None:
        if self._blind_reason:
            log.warning("LiDAR sees again after %d blind scans", self.scans_blind)
            self._blind_reason = ""
        last = self._lidar_last_s
        if last is None or scan.stamp_s - last > self.cfg.safety.lidar_timeout_s:
            self.intrusion.forget()  # what reappears after a gap did not walk in
        self._lidar_last_s = scan.stamp_s

    def _blind(self, scan: Scan, reason: str) -> None:
        if not self._blind_reason:
            log.warning("LiDAR scan cannot see: %s", reason)
        self._blind_last_s = scan.stamp_s
        self.scans_blind += 1
        self._blind_reason = reason


def _to_vehicle(world: list[tuple[float, float]], pose: Pose2D) -> list[tuple[float, float]]:
    if not world:
        return []
    xy = enu_to_vehicle_xy(np.array(world), pose.x_m, pose.y_m, pose.yaw_rad)
    return [tuple(v) for v in xy.tolist()]


def _ground_inside(ground_xy: np.ndarray, x: float, y: float, r: float, min_points: int) -> bool:
    """At least ``min_points`` ground returns (vehicle frame) inside the disc."""
    if not len(ground_xy):
        return False
    box = (np.abs(ground_xy[:, 0] - x) <= r) & (np.abs(ground_xy[:, 1] - y) <= r)
    if np.count_nonzero(box) < min_points:
        return False
    g = ground_xy[box]
    return int(np.count_nonzero(np.hypot(g[:, 0] - x, g[:, 1] - y) <= r)) >= min_points

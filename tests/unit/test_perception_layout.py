"""perceive() with its points kept as (3, N) rows until the region of interest is cut (issue
22: the same work in fewer, contiguous passes) against the function as it was, kept here as
the reference: on simulated scans (flat, on a slope, pitched, across the lane, with the
lane's rows and the map's trunks or without), de-skewed at several speeds and yaw rates,
levelled by a roll and pitch, on random points and on a plain (N, 3) array, every product
is the same to the bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_base.messages import Obstacle, Pose2D
from mower_ctl import perception as P
from mower_ctl.clusters import cluster_2d, could_be_person, describe_clusters
from mower_ctl.config.lidar import MountPose, PerceptionConfig
from sim_hw.world import OrchardWorld
from tests.unit.test_perception import CFG as CFG_NOW
from tests.unit.test_perception import MOUNT, scan_from, scenario

# the reference predates perception.overhead_m (tested in test_overhead.py): off here
CFG = dataclasses.replace(CFG_NOW, overhead_m=0.0)


def old_deskew(xyz, dt_s, speed_mps: float, yaw_rate_radps: float) -> np.ndarray:
    """perception.deskew as it was (commit 3984f8d)."""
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
    x, y = xyz[:, 0], xyz[:, 1]
    out = np.empty_like(xyz, dtype=np.float32)
    out[:, 0] = c * x - s * y + v * fx
    out[:, 1] = s * x + c * y + v * fy
    out[:, 2] = xyz[:, 2]
    return out


def old_perceive(
    points: np.ndarray,
    pose: Pose2D,
    mount: MountPose,
    cfg: PerceptionConfig,
    rows: P.RowGeometry | None = None,
    *,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    stamp_s: float | None = None,
    scan_stamp_s: float | None = None,
) -> P.PerceptionResult:
    """mower_ctl/perception.py perceive before the column layout (commit 3984f8d)."""
    if points.dtype.names is not None:  # the decoder's fields, read in place
        fields = points["x"], points["y"], points["z"]
        xyz = P._to_vehicle_columns(*fields, mount, roll_rad, pitch_rad).T  # (N, 3) view
    else:
        xyz = P.sensor_to_vehicle(P.xyz_of(points), mount, roll_rad, pitch_rad)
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
        near = P.roi_mask(xyz, cfg, mount, margin_m=margin + 0.01, min_range=False)
        xyz = old_deskew(xyz[near], dt[near], pose.speed_mps, pose.yaw_rate_radps)
    xyz = xyz[P.roi_mask(xyz, cfg, mount)]
    ground = P.fit_ground(xyz, cfg)
    h = xyz[:, 2] - ground.height(xyz[:, 0], xyz[:, 1])
    above = (h > cfg.ground_threshold_m) & (h < cfg.max_height_m)
    ng = xyz[above]
    hn = h[above]
    shape = (
        int(math.ceil((cfg.roi_x_max_m - cfg.roi_x_min_m) / cfg.cluster_cell_m)) + 1,
        int(math.ceil((cfg.roi_y_max_m - cfg.roi_y_min_m) / cfg.cluster_cell_m)) + 1,
    )
    labels = cluster_2d(ng[:, :2], cfg.cluster_cell_m, (cfg.roi_x_min_m, cfg.roi_y_min_m), shape)
    clusters = describe_clusters(ng, hn, labels, (mount.x_m, mount.y_m), cfg.cluster_min_points)
    obstacles: list[Obstacle] = []
    members: list[Obstacle] = []
    fit = None
    along = None
    if clusters:
        cxy = np.array([(c.x_m, c.y_m) for c in clusters])
        wxy = P.vehicle_to_world_xy(cxy, pose)
        if rows is not None:
            radius = np.array([c.radius_m for c in clusters])
            sized = np.array([could_be_person(c.height_m, 2 * c.radius_m, cfg) for c in clusters])
            fit = (
                P._fit_lane(cxy, wxy, radius, sized, pose, rows, cfg)
                if cfg.row_fit.enabled
                else None
            )
            if fit is not None and rows.trunks is not None and cfg.row_fit.along_from_map:
                s_prior, _ = rows.frame.to_row(pose.x_m, pose.y_m)
                along = P.match_along(fit, float(s_prior), rows.trunks, cfg.row_fit)
            if fit is not None:  # the lane where its trunks are, whatever the pose's error
                sn, cs = math.sin(fit.heading_rad), math.cos(fit.heading_rad)
                d = fit.lateral_m + cxy[:, 0] * sn + cxy[:, 1] * cs
            else:
                _, d = rows.to_row(wxy[:, 0], wxy[:, 1])
            on_row = np.abs(np.abs(d) - rows.width_m / 2.0) <= cfg.row_band_m
            if rows.trunks is not None:
                on_row &= ~P._person_off_trunks(sized, wxy, d, rows, cfg)
        else:
            on_row = np.zeros(len(clusters), dtype=bool)
        for c, (wx, wy), row in zip(clusters, wxy, on_row, strict=True):
            person = not row and could_be_person(c.height_m, 2.0 * c.radius_m, cfg)
            ob = Obstacle(float(wx), float(wy), c.radius_m, c.height_m, c.points, "enu", person)
            (members if row else obstacles).append(ob)
    return P.PerceptionResult(
        stamp_s=pose.stamp_s if stamp_s is None else stamp_s,
        obstacles=tuple(obstacles),
        row_members=tuple(members),
        ground=ground,
        nonground_vehicle=ng,
        points_in=len(xyz),
        points_ground=int(len(xyz) - np.count_nonzero(h > cfg.ground_threshold_m)),
        row_fit=fit,
        row_along=along,
        ground_xy_vehicle=xyz[~(h > cfg.ground_threshold_m), :2],
    )


def same(a: P.PerceptionResult, b: P.PerceptionResult) -> None:
    assert a.obstacles == b.obstacles and a.row_members == b.row_members
    assert a.ground == b.ground
    assert a.nonground_vehicle.dtype == b.nonground_vehicle.dtype
    assert np.array_equal(a.nonground_vehicle, b.nonground_vehicle)
    assert np.array_equal(a.ground_xy_vehicle, b.ground_xy_vehicle)
    assert (a.points_in, a.points_ground, a.stamp_s) == (b.points_in, b.points_ground, b.stamp_s)
    assert (a.row_fit is None) == (b.row_fit is None) and a.row_along == b.row_along
    if a.row_fit is not None:
        for f in ("lateral_m", "heading_rad", "trunks_left", "trunks_right", "rms_m", "spread_m"):
            assert getattr(a.row_fit, f) == getattr(b.row_fit, f)
        for f in ("cov", "along_m", "side"):
            assert np.array_equal(getattr(a.row_fit, f), getattr(b.row_fit, f))


MOTIONS = [(0.0, 0.0), (0.6, 0.0), (0.8, 0.5), (-0.4, -0.3), (1.5, 1e-7)]


@pytest.mark.parametrize("slope_deg, pitch_deg, s0, d0", [
    (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 6.0, 0.7), (4.0, 0.0, 3.0, -0.5), (0.0, 2.5, 10.0, 0.0),
])  # fmt: skip
def test_simulated_scans_give_the_same_products(slope_deg, pitch_deg, s0, d0) -> None:
    sc = scenario(slope_deg=slope_deg)
    world = OrchardWorld.from_scenario(sc)
    rows = P.RowGeometry.from_scenario(sc)
    pts, pose0, pitch = scan_from(world, s0, d0, extra_pitch_deg=pitch_deg, seed=3)
    fits = 0
    for speed, rate in MOTIONS:
        pose = Pose2D(0.05, pose0.x_m, pose0.y_m, pose0.yaw_rad, speed, rate)
        for lane in (rows, None):
            for roll, pch in ((0.0, 0.0), (0.01, -pitch)):
                kw = dict(roll_rad=roll, pitch_rad=pch, scan_stamp_s=0.0)
                new = P.perceive(pts, pose, MOUNT, CFG, lane, **kw)
                same(new, old_perceive(pts, pose, MOUNT, CFG, lane, **kw))
                fits += new.row_fit is not None
                assert new.points_in > 1000 and len(new.nonground_vehicle) > 50
    assert fits >= 5  # the row fit and the map's trunks are part of what was compared


def test_random_points_and_a_plain_array() -> None:
    from drivers import vlp16

    rng = np.random.default_rng(7)
    for _ in range(5):
        n = int(rng.integers(2000, 30000))
        pts = np.zeros(n, dtype=vlp16.POINT_DTYPE)
        pts["x"] = rng.uniform(-12.0, 25.0, n)
        pts["y"] = rng.uniform(-8.0, 8.0, n)
        pts["z"] = rng.uniform(-1.2, 1.5, n)
        pts["time_s"] = np.sort(rng.uniform(0.0, 0.1, n))
        pose = Pose2D(5.0, 1.0, 2.0, 0.3, float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))
        mount = MountPose(x_m=0.4, z_m=0.9, pitch_deg=float(rng.uniform(-5, 5)), yaw_deg=1.0)
        cfg = PerceptionConfig(overhead_m=0.0)
        kw = dict(roll_rad=0.02, pitch_rad=-0.01, scan_stamp_s=4.95)
        same(P.perceive(pts, pose, mount, cfg, **kw), old_perceive(pts, pose, mount, cfg, **kw))
        plain = np.column_stack([pts["x"], pts["y"], pts["z"]])
        same(P.perceive(plain, pose, mount, cfg), old_perceive(plain, pose, mount, cfg))


@pytest.mark.parametrize("speed, rate", [(0.8, 0.4), (-0.5, 0.0), (1.2, -1e-7)])
def test_deskew_is_what_it_was(speed, rate) -> None:
    rng = np.random.default_rng(2)
    xyz = rng.uniform(-5, 5, (1000, 3)).astype(np.float32)
    dt = rng.uniform(-0.05, 0.05, 1000)
    out = P.deskew(xyz, dt, speed, rate)
    assert out.shape == (1000, 3) and out.dtype == np.float32
    assert np.array_equal(out, old_deskew(xyz, dt, speed, rate))
    assert not np.array_equal(out[:, :2], xyz[:, :2])  # it moved them

"""Clusters of a scan's returns in the vehicle frame: an occupancy grid of
``perception.cluster_cell_m`` and its 8-connected components, each cluster's centre, radius,
height and width from its silhouette seen from the sensor, and the person-size test.

Pure functions over arrays; perception (mower_ctl/perception.py) and the overhead returns'
rules (mower_ctl/overhead.py) both build on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mower_ctl.config.lidar import PerceptionConfig

HORIZONTAL_STEP_RAD = math.radians(0.1991)  # VLP-16 at 600 rpm: one firing sequence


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
    ix, iy, inside = cells_of(xy, cell_m, origin, shape)
    grid = np.zeros(shape, dtype=bool)
    grid[ix[inside], iy[inside]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    out = np.full(len(xy), -1, dtype=np.int64)
    out[inside] = lab[ix[inside], iy[inside]] - 1
    return out, lab


def cells_of(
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
            float(cx[i]),
            float(cy[i]),
            float(radius[i]),
            float(hmax[i]),
            int(total[i]),
            float(seen_width[i]),
            int(i),
        )  # fmt: skip
        for i in keep
    ]


def could_be_person(height_m: float, width_m: float, cfg: PerceptionConfig) -> bool:
    """A cluster of a person's size: height and width within the configured bounds."""
    return (
        cfg.person_min_height_m <= height_m <= cfg.person_max_height_m
        and cfg.person_min_width_m <= width_m <= cfg.person_max_width_m
    )

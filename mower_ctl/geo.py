"""Frames: WGS84 <-> local ENU around a datum (pymap3d, exact), ENU <-> row frame, yaw/heading.

Pure functions. ENU: x east, y north, z up. Yaw counter-clockwise from east (radians); a
heading is degrees clockwise from north: yaw = pi/2 - radians(heading). Row frame: s along
the row from ``origin`` in the direction ``bearing_deg`` (clockwise from north), d lateral,
positive to the left of +s (docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from mower_base.messages import Pose2D
from mower_base.scenario import World


def wrap_pi(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def heading_deg_to_yaw_rad(heading_deg: float) -> float:
    return wrap_pi(math.pi / 2.0 - math.radians(heading_deg))


def yaw_rad_to_heading_deg(yaw_rad: float) -> float:
    return math.degrees(math.pi / 2.0 - yaw_rad) % 360.0


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """A local ENU tangent frame at a WGS84 datum (ellipsoidal height)."""

    lat0_deg: float
    lon0_deg: float
    h0_m: float = 0.0

    @classmethod
    def from_world(cls, world: World) -> LocalFrame:
        d = world.datum
        return cls(d.lat_deg, d.lon_deg, d.alt_m)

    def to_enu(self, lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
        e, n, u = pymap3d.geodetic2enu(
            lat_deg, lon_deg, h_m, self.lat0_deg, self.lon0_deg, self.h0_m
        )
        return float(e), float(n), float(u)

    def to_geodetic(self, e_m: float, n_m: float, u_m: float = 0.0) -> tuple[float, float, float]:
        lat, lon, h = pymap3d.enu2geodetic(e_m, n_m, u_m, self.lat0_deg, self.lon0_deg, self.h0_m)
        return float(lat), float(lon), float(h)


def geodetic_to_enu(
    lat_deg: float, lon_deg: float, h_m: float, datum: tuple[float, float, float]
) -> tuple[float, float, float]:
    return LocalFrame(*datum).to_enu(lat_deg, lon_deg, h_m)


def enu_to_geodetic(
    e_m: float, n_m: float, u_m: float, datum: tuple[float, float, float]
) -> tuple[float, float, float]:
    return LocalFrame(*datum).to_geodetic(e_m, n_m, u_m)


@dataclass(frozen=True, slots=True)
class RowFrame:
    """ENU <-> (s, d) for a row starting at ``origin_enu_m`` with bearing ``bearing_deg``."""

    origin_enu_m: tuple[float, float] = (0.0, 0.0)
    bearing_deg: float = 0.0

    @classmethod
    def from_world(cls, world: World) -> RowFrame:
        return cls(tuple(world.row_origin_enu_m), world.row_bearing_deg)

    @property
    def yaw_rad(self) -> float:
        """Yaw (ENU) of the +s direction."""
        return heading_deg_to_yaw_rad(self.bearing_deg)

    def _axes(self) -> tuple[float, float, float, float]:
        b = math.radians(self.bearing_deg)
        ux, uy = math.sin(b), math.cos(b)  # +s in ENU
        return ux, uy, -uy, ux  # +d = +s rotated 90 deg counter-clockwise (left)

    def reversed_at(self, s_m: float) -> RowFrame:
        """The same line the other way, its origin at ``s_m`` of this one (d's sign flips)."""
        return RowFrame(self.to_enu(s_m, 0.0), (self.bearing_deg + 180.0) % 360.0)

    def to_row(self, x_m: float, y_m: float) -> tuple[float, float]:
        ux, uy, lx, ly = self._axes()
        dx, dy = x_m - self.origin_enu_m[0], y_m - self.origin_enu_m[1]
        return dx * ux + dy * uy, dx * lx + dy * ly

    def to_enu(self, s_m: float, d_m: float) -> tuple[float, float]:
        ux, uy, lx, ly = self._axes()
        return (
            self.origin_enu_m[0] + s_m * ux + d_m * lx,
            self.origin_enu_m[1] + s_m * uy + d_m * ly,
        )

    def to_row_array(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) ENU -> (N, 2) [s, d]."""
        ux, uy, lx, ly = self._axes()
        d = np.asarray(xy, dtype=float) - np.asarray(self.origin_enu_m)
        return np.column_stack((d @ np.array([ux, uy]), d @ np.array([lx, ly])))

    def to_enu_array(self, sd: np.ndarray) -> np.ndarray:
        ux, uy, lx, ly = self._axes()
        sd = np.asarray(sd, dtype=float)
        return (
            np.asarray(self.origin_enu_m)
            + np.outer(sd[:, 0], [ux, uy])
            + np.outer(sd[:, 1], [lx, ly])
        )

    def yaw_to_row(self, yaw_rad: float) -> float:
        """ENU yaw -> angle from +s, counter-clockwise (towards +d)."""
        return wrap_pi(yaw_rad - self.yaw_rad)

    def yaw_from_row(self, row_yaw_rad: float) -> float:
        return wrap_pi(row_yaw_rad + self.yaw_rad)


def vehicle_to_world_xy(xy: np.ndarray, pose: Pose2D) -> np.ndarray:
    """Vehicle-frame points (..., 2) of ``pose`` -> ENU: the inverse of enu_to_vehicle_xy."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([pose.x_m + c * x - s * y, pose.y_m + s * x + c * y], axis=-1)


def enu_to_vehicle_xy(xy: np.ndarray, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    """ENU points (N, 2) -> the vehicle frame of a pose at (x_m, y_m, yaw_rad): x ahead,
    y to the left."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    dx, dy = xy[:, 0] - x_m, xy[:, 1] - y_m
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])

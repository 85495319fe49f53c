"""Does a LiDAR scan prove that the sensor can see? Pure.

A fresh scan is not an empty field. A covered or failed laser still sends packets, with all
returns zero; a range filter that drops every return (``lidar.min_range_m`` beyond the
ground) gives fresh scans of no points. Either way the scans keep arriving and the robot
would drive into whatever it cannot see. So a scan counts only when it proves it sees:

* the lower rings that must hit flat ground close by (a ground range, from the mount height
  and the beam's depression, between the receiver's minimum range and
  ``visible_max_ground_range_m``, for every mount tilt) are the proof: ground that near
  returns a laser at any grass or soil, and trunks or obstacles in the way return too;
* at least ``min_ground_return_share`` of their firings in the scan returned a point the
  receiver kept (``Scan.ring_returns`` against ``Scan.firings_per_ring``);
* at least ``MIN_PROOF_RINGS`` rings qualify at all: a configuration or mount whose lower
  rings cannot reach the ground inside the range limits can never prove anything.

The perception's ground fit is the second half of the proof (the controller checks it when
it perceives the scan): no ground plane found means no proof either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_base.messages import Scan
from mower_ctl.config.lidar import MountPose, PerceptionConfig

MIN_PROOF_RINGS = 2


@dataclass(frozen=True, slots=True)
class Visibility:
    sees: bool
    proof_rings: int  # rings that must hit the ground near by
    share: float  # of their firings, those that returned (0..1; 0 without proof rings)
    reason: str  # "" when it sees, else what is missing


def proof_rings(
    elevations_deg: tuple[float, ...],
    mount: MountPose,
    min_range_m: float,
    max_ground_range_m: float,
) -> np.ndarray:
    """Indices of the rings whose beams meet flat ground between ``min_range_m`` and
    ``max_ground_range_m`` of slant range at every azimuth, whatever the mount's tilt."""
    e = np.radians(np.asarray(elevations_deg, dtype=float))
    tilt = math.hypot(math.radians(mount.pitch_deg), math.radians(mount.roll_deg))
    shallow, steep = e + tilt, e - tilt  # the beam's depression varies by azimuth
    with np.errstate(divide="ignore"):
        far = np.where(shallow < 0, mount.z_m / np.sin(-shallow), np.inf)
        near = np.where(steep < 0, mount.z_m / np.sin(-steep), np.inf)
    return np.flatnonzero((far <= max_ground_range_m) & (near >= min_range_m))


def scan_visibility(
    scan: Scan, mount: MountPose, lidar_min_range_m: float, cfg: PerceptionConfig
) -> Visibility:
    """Whether ``scan`` proves the sensor sees (see the module docstring)."""
    if scan.ring_returns is None or scan.firings_per_ring <= 0 or not scan.ring_elevation_deg:
        return Visibility(False, 0, 0.0, "no ring statistics")
    rings = proof_rings(
        scan.ring_elevation_deg, mount, lidar_min_range_m, cfg.visible_max_ground_range_m
    )
    if len(rings) < MIN_PROOF_RINGS:
        return Visibility(False, len(rings), 0.0, "no ring can reach the ground in range")
    returned = int(np.asarray(scan.ring_returns)[rings].sum())
    share = min(1.0, returned / (scan.firings_per_ring * len(rings)))
    if share < cfg.min_ground_return_share:
        return Visibility(False, len(rings), share, f"ground returns {100 * share:.0f} %")
    return Visibility(True, len(rings), share, "")

"""Pose configuration: GNSS and IMU devices and the EKF (sections ``gnss``, ``imu``, ``fusion``).

Vehicle frame: x forward, y left, origin at the vehicle reference point (the point fusion
reports). Headings in degrees clockwise from north at the edges; the EKF works in radians.

Example (vehicle)::

    gnss:
      port: /dev/gnss            # udev symlink; a missing device fails at start (must_exist)
      lever_arm_x_m: 0.35        # antenna 35 cm ahead of the reference point
      heading_offset_deg: 90.0   # dual-antenna baseline mounted across the vehicle
    imu:
      port: /dev/imu
      use_yaw: false             # 6-axis IMU: its yaw is relative, do not fuse it
    fusion:
      sigma_by_quality_m: {4: 0.02, 5: 0.3}   # use RTK fixed and float only

Simulation: ``gnss.port_file`` / ``imu.port_file`` name the JSON file sim_hw writes with the
pty paths (``sim_hw.pty_device.write_device_paths``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from drivers.serial_config import GnssPortConfig, ImuPortConfig
from mower_base.params import param, param_like
from mower_base.robot import NOMINAL, Antenna, Robot

# GGA quality -> 1-sigma horizontal position noise (m) when no GST is available.
# Qualities not listed (0 none, 3 PPS, 6 dead reckoning, 7 manual, 8 simulation) are not used.
DEFAULT_SIGMA_BY_QUALITY_M: Mapping[int, float] = MappingProxyType(
    {4: 0.02, 5: 0.3, 2: 0.8, 1: 2.5}
)
# The GGA qualities of a measured position: 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float.
# 0 (no fix), 6 (dead reckoning), 7 (manual input) and 8 (simulation) are not measurements.
GGA_QUALITIES = (1, 2, 3, 4, 5)


@dataclass(frozen=True, slots=True)
class GnssConfig(GnssPortConfig):
    """The receiver's port (the driver's section) and where its antenna is (the robot's
    description declares the range; the default is the nominal robot's)."""

    lever_arm_x_m: float = param_like(Antenna, "lever_arm_x_m", NOMINAL.antenna.lever_arm_x_m)
    lever_arm_y_m: float = param_like(Antenna, "lever_arm_y_m", NOMINAL.antenna.lever_arm_y_m)
    heading_offset_deg: float = param_like(
        Antenna, "heading_offset_deg", NOMINAL.antenna.heading_offset_deg
    )
    use_heading: bool = param(True, doc="use the dual-antenna heading (HDT/THS/KSXT)")
    heading_sigma_deg: float = param(0.3, ge=0.001, le=45)


@dataclass(frozen=True, slots=True)
class ImuConfig(ImuPortConfig):
    """The IMU's port (the driver's section), its mounting and what the fusion uses."""

    yaw_offset_deg: float = param_like(Robot, "imu_yaw_offset_deg", NOMINAL.imu_yaw_offset_deg)
    use_gyro: bool = param(True)
    gyro_sigma_radps: float = param(0.01, ge=1e-5, le=10, doc="z rate noise used by the EKF")
    use_yaw: bool = param(True, doc="use the IMU's absolute yaw (magnetometer-aided)")
    yaw_sigma_deg: float = param(3.0, ge=0.001, le=90)
    yaw_update_period_s: float = param(
        0.2, ge=0, le=60, doc="at most one IMU yaw update per period"
    )


@dataclass(frozen=True, slots=True)
class FusionConfig:
    accel_noise_mps2: float = param(
        0.3, ge=1e-4, le=100, doc="process noise on speed (white accel)"
    )
    yaw_accel_noise_radps2: float = param(0.5, ge=1e-4, le=100, doc="process noise on yaw rate")
    gyro_bias_walk_radps: float = param(2e-4, ge=1e-7, le=1, doc="bias random walk per sqrt(s)")
    odo_scale_walk: float = param(1e-4, ge=1e-7, le=1, doc="odometry scale random walk per sqrt(s)")
    pose_noise_m: float = param(0.002, ge=0, le=10, doc="extra position process noise per sqrt(s)")
    init_gyro_bias_sigma_radps: float = param(0.02, ge=1e-6, le=1)
    init_odo_scale_sigma: float = param(0.05, ge=1e-6, le=1)
    odo_speed_sigma_mps: float = param(0.02, ge=1e-4, le=10, doc="odometry speed noise")
    odo_yaw_rate_sigma_radps: float = param(0.2, ge=1e-4, le=10, doc="skid-steer yaw rate noise")
    gst_sigma_floor_m: float = param(
        0.008, ge=1e-4, le=10, doc="GST sigmas are never trusted below this"
    )
    sigma_by_quality_m: Mapping[int, float] = param(
        default_factory=lambda: DEFAULT_SIGMA_BY_QUALITY_M,
        ge=1e-3,
        le=100,
        keys={"choices": GGA_QUALITIES},
        max_items=len(GGA_QUALITIES),
        doc="GGA quality -> horizontal sigma (m) without GST; unlisted qualities are ignored",
    )
    gst_trusted_qualities: tuple[int, ...] = param(
        (4,),
        choices=GGA_QUALITIES,
        max_items=len(GGA_QUALITIES),
        doc="GGA qualities whose GST sigma may go below sigma_by_quality_m; for the others the "
        "table is a floor (a float solution's GST understates its error under canopy)",
    )
    rows_reuse_max: float = param(
        1000.0, ge=1, le=1e6,
        doc="a fit's error is where its trunks stand off the lines, and the next scan sees the "
        "same trunks: above 1, a fit's covariance is scaled by its spread along the row over "
        "the travel since the last fit used, at most this (a robot standing still learns "
        "next to nothing from one scene seen again); 1: each fit independent (the default "
        "before 2026-12-25; no real fit is: docs/canopy.md). The gate still judges each fit "
        "by its own covariance",
    )  # fmt: skip
    untrusted_correlation_s: float = param(
        10.0, ge=0, le=600,
        doc="a fix of a quality outside gst_trusted_qualities (float, single) errs alike for "
        "this long: its variance is scaled by this time over the time since the last one used, "
        "so the fixes of one such time weigh as one (0: each fix independent); 10 s: a float's "
        "wander under foliage lasts seconds to tens of seconds. The gate still judges each "
        "fix by its own sigma",
    )  # fmt: skip
    gate_chi2_1dof: float = param(10.83, ge=0.1, le=1000, doc="Mahalanobis gate, 1 dof (99.9 %)")
    gate_chi2_2dof: float = param(13.82, ge=0.1, le=1000, doc="Mahalanobis gate, 2 dof (99.9 %)")
    gnss_reset_after_s: float = param(
        2.0,
        ge=0,
        le=60,
        doc="every fix rejected this long: re-initialize the position from the fix (0: never)",
    )
    rows_reset_after_s: float = param(
        1.0,
        ge=0,
        le=60,
        doc="every row fit refused this long while no RTK fixed fix is in use, the fits "
        "agreeing across the lane within rows_reset_spread_m: the filter is taken to be wrong "
        "across the lane and moved onto them (0: never)",
    )
    rows_reset_spread_m: float = param(
        0.05,
        ge=0.001,
        le=1.0,
        doc="how far the refused fits may lie from their median across the lane",
    )
    rows_reset_max_m: float = param(
        0.5,
        ge=0.01,
        le=2.0,
        doc="the refused fits move the filter at most this far across the lane: farther, "
        "they are another lane's rows (a lane is 2.5 m or more wide)",
    )
    max_predict_step_s: float = param(
        0.05, ge=0.001, le=1.0, doc="predict in sub-steps of this size"
    )
    fixed_return_max_step_m: float = param(
        0.015,
        ge=0,
        le=10,
        doc="once a trusted fix (RTK fixed) follows a worse one, a fix moves the position at "
        "most this much, for fixed_return_window_s: the pose converges over a few epochs "
        "instead of jumping (0: no limit)",
    )
    fixed_return_window_s: float = param(
        5.0, ge=0, le=120, doc="how long after RTK fixed returns its fixes are step-limited"
    )

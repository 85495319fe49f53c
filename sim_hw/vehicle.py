"""Skid-steer kinematic vehicle: the true planar state (ENU x, y, yaw) for the other simulated
sensors, integrated from the emulated drives' wheel ground speeds."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class SkidSteerVehicle:
    """x east, y north (m), yaw counter-clockwise from east (rad)."""

    track_width_m: float
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    distance_m: float = 0.0

    def step(self, dt_s: float, left_mps: float, right_mps: float) -> None:
        """Advance by ``dt_s`` with the sides' ground speeds (exact arc integration)."""
        v = 0.5 * (left_mps + right_mps)
        w = (right_mps - left_mps) / self.track_width_m
        if abs(w) < 1e-9:
            self.x_m += v * dt_s * math.cos(self.yaw_rad)
            self.y_m += v * dt_s * math.sin(self.yaw_rad)
        else:
            yaw1 = self.yaw_rad + w * dt_s
            r = v / w
            self.x_m += r * (math.sin(yaw1) - math.sin(self.yaw_rad))
            self.y_m -= r * (math.cos(yaw1) - math.cos(self.yaw_rad))
        self.yaw_rad = math.atan2(
            math.sin(self.yaw_rad + w * dt_s), math.cos(self.yaw_rad + w * dt_s)
        )
        self.speed_mps = v
        self.yaw_rate_radps = w
        self.distance_m += abs(v) * dt_s

    def step_drives(self, dt_s: float, drives: object) -> None:
        """Advance with the mean side speeds of a :class:`sim_hw.drives.SimDrives`."""
        left, right = drives.side_speeds_mps()  # type: ignore[attr-defined]
        self.step(dt_s, left, right)

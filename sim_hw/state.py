"""True vehicle state handed to the emitters each step (the vehicle model is elsewhere)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TrueState:
    """Ground truth in the local ENU frame; yaw counter-clockwise from east."""

    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    accel_mps2: float = 0.0  # along-track acceleration (for the accelerometer)

    def extrapolate(self, dt_s: float) -> TrueState:
        """First-order motion over a short ``dt_s`` (may be negative)."""
        yaw_mid = self.yaw_rad + 0.5 * self.yaw_rate_radps * dt_s
        v = self.speed_mps + self.accel_mps2 * 0.5 * dt_s
        return TrueState(
            self.x_m + v * math.cos(yaw_mid) * dt_s,
            self.y_m + v * math.sin(yaw_mid) * dt_s,
            self.yaw_rad + self.yaw_rate_radps * dt_s,
            self.speed_mps + self.accel_mps2 * dt_s,
            self.yaw_rate_radps,
            self.accel_mps2,
        )

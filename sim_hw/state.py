"""True vehicle state handed to the emitters each step (the vehicle model is elsewhere)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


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


def emit_due(
    t_from_s: float,
    t_to_s: float,
    rate_hz: float,
    state: TrueState,
    render: Callable[[float, TrueState], bytes],
    device: Any = None,
) -> bytes:
    """The bytes of every output instant k / rate in (t_from, t_to], each rendered from the
    state extrapolated back to its instant, also written to ``device`` when there is one."""
    out = bytearray()
    k0 = math.floor(t_from_s * rate_hz + 1e-9) + 1
    k1 = math.floor(t_to_s * rate_hz + 1e-9)
    for k in range(k0, k1 + 1):
        t = k / rate_hz
        out += render(t, state.extrapolate(t - t_to_s))
    if device is not None and out:
        device.write(bytes(out))
    return bytes(out)

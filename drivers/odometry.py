"""Skid-steer odometry from wheel encoder counts (pure; the drive set supplies WheelState).

Each side's travel is the mean of its wheels' count increments (int32 wrap-around handled)
times the metres of one count (:class:`drivers.wheels.WheelUnits`; the side of each wheel is
:func:`drivers.wheels.wheel_side`); distance = (left + right) / 2 and
dyaw = (right - left) / track_width, with the *effective* track width of a skid-steer
vehicle (larger than the geometric one because the wheels slip sideways when turning).

The increment's speed and yaw rate come from the drives' own velocity readings
(WheelState.velocity_mps, object 0x606C) when every side has one: the count increment over
the gap between two *receive* times is only as good as the host's timing, and TPDOs that
arrive in bursts (a busy host, a USB-CAN adapter) make it jump by tens of percent.
The velocity readings are checked against the counts over windows of ``CHECK_WINDOW_S``
(where receive-time jitter averages out): a side whose integrated velocity misses its count
distance by more than ``CHECK_TOL_M`` + ``CHECK_TOL_FRACTION`` (a frozen or mis-scaled
0x606C) makes the speed come from the counts until a later window agrees again.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import replace

from drivers.drive_config import DrivesConfig
from drivers.wheels import LEFT, RIGHT, WheelUnits, side_means, wheel_side
from mower_base.messages import Odometry, WheelState

log = logging.getLogger(__name__)

_SPAN = 1 << 32
CHECK_WINDOW_S = 0.5
CHECK_TOL_M = 0.05
CHECK_TOL_FRACTION = 0.2


def count_delta(new_counts: int, old_counts: int, bits: int = 32) -> int:
    """Signed increment between two readings of a ``bits``-wide wrapping counter."""
    span = 1 << bits
    half = span >> 1
    return ((new_counts - old_counts + half) % span) - half


class SkidSteerOdometry:
    """Turns successive WheelState batches into :class:`Odometry` increments."""

    def __init__(
        self,
        *,
        radius_m: float,
        gear_ratio: float,
        counts_per_rev: int,
        track_width_m: float,
    ) -> None:
        if not track_width_m > 0:
            raise ValueError(f"track width must be positive (got {track_width_m})")
        self.m_per_count = WheelUnits(radius_m, gear_ratio, counts_per_rev).m_per_count
        self.track_width_m = track_width_m
        self._last: dict[str, int] = {}
        self._last_stamp_s: float | None = None
        self.velocity_trusted = True  # the drives' velocity agreed with the counts (or untested)
        self.counters: dict[str, int] = {"velocity_disagrees": 0}
        self._window_s = 0.0
        self._window_m = {LEFT: [0.0, 0.0], RIGHT: [0.0, 0.0]}  # [counts, velocity x dt]

    @classmethod
    def from_config(cls, cfg: DrivesConfig) -> SkidSteerOdometry:
        """From the ``drives`` section."""
        w = cfg.wheel
        return cls(
            radius_m=w.radius_m,
            gear_ratio=w.gear_ratio,
            counts_per_rev=w.counts_per_rev,
            track_width_m=cfg.track_width_m,
        )

    def update(self, states: Iterable[WheelState]) -> Odometry | None:
        """Increment since the previous call that had data; None for the first or an empty one."""
        states = list(states)
        if not states:
            return None
        stamp = max(s.stamp_s for s in states)
        deltas: dict[str, list[float]] = {LEFT: [], RIGHT: []}
        speeds: dict[str, list[float]] = {LEFT: [], RIGHT: []}
        for s in states:
            side = wheel_side(s.wheel)
            old = self._last.get(s.wheel)
            self._last[s.wheel] = s.position_counts
            if old is not None:
                deltas[side].append(count_delta(s.position_counts, old) * self.m_per_count)
            if math.isfinite(s.velocity_mps):
                speeds[side].append(s.velocity_mps)
        prev_stamp, self._last_stamp_s = self._last_stamp_s, stamp
        if prev_stamp is None or not deltas[LEFT] or not deltas[RIGHT]:
            return None
        left, right = side_means(deltas)
        dt = stamp - prev_stamp
        inc = odometry_increment(left, right, self.track_width_m, stamp, dt)
        if not (speeds[LEFT] and speeds[RIGHT]):
            return inc
        vl, vr = side_means(speeds)
        self._check_velocity(left, right, vl * dt, vr * dt, dt)
        if not self.velocity_trusted:
            return inc
        return replace(
            inc, speed_mps=0.5 * (vl + vr), yaw_rate_radps=(vr - vl) / self.track_width_m
        )

    def _check_velocity(self, left_m: float, right_m: float, vl_m: float, vr_m: float, dt: float):
        """Integrate both sides' count and velocity distances; judge once a window is full."""
        w = self._window_m
        for side, counts_m, vel_m in ((LEFT, left_m, vl_m), (RIGHT, right_m, vr_m)):
            w[side][0] += counts_m
            w[side][1] += vel_m
        self._window_s += dt
        if self._window_s < CHECK_WINDOW_S:
            return
        agree = all(abs(c - v) <= CHECK_TOL_M + CHECK_TOL_FRACTION * abs(c) for c, v in w.values())
        if not agree:
            self.counters["velocity_disagrees"] += 1
        if agree != self.velocity_trusted:
            log.warning(
                "odometry: the drives' velocity %s the counts (%s): speed from %s",
                "agrees with" if agree else "disagrees with",
                ", ".join(f"{k} {c:.3f} vs {v:.3f} m" for k, (c, v) in w.items()),
                "the velocity" if agree else "the counts",
            )
        self.velocity_trusted = agree
        self._window_s = 0.0
        self._window_m = {LEFT: [0.0, 0.0], RIGHT: [0.0, 0.0]}


def odometry_increment(
    left_m: float, right_m: float, track_width_m: float, stamp_s: float, dt_s: float
) -> Odometry:
    distance = 0.5 * (left_m + right_m)
    dyaw = (right_m - left_m) / track_width_m
    rate = 1.0 / dt_s if dt_s > 0 else 0.0
    return Odometry(
        stamp_s=stamp_s,
        dt_s=dt_s,
        distance_m=distance,
        dyaw_rad=dyaw,
        speed_mps=distance * rate,
        yaw_rate_radps=dyaw * rate,
    )


def integrate(pose: tuple[float, float, float], odom: Odometry) -> tuple[float, float, float]:
    """Dead-reckon (x, y, yaw) by one increment (midpoint heading)."""
    x, y, yaw = pose
    mid = yaw + 0.5 * odom.dyaw_rad
    return (
        x + odom.distance_m * math.cos(mid),
        y + odom.distance_m * math.sin(mid),
        yaw + odom.dyaw_rad,
    )

"""Clocks: the vehicle's monotonic clock and the simulator's stepped clock."""

from __future__ import annotations

import math
import os
import time


class MonotonicClock:
    """``time.monotonic()`` seconds; ``sleep_until`` paces the real-time loop."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        dt = t_s - time.monotonic()
        if dt > 0:
            time.sleep(dt)


class SimClock:
    """A clock that only moves when told: lockstep runs are deterministic and fast."""

    def __init__(self, start_s: float = 0.0):
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> float:
        if dt_s < 0:
            raise ValueError("time does not run backwards")
        self._t += dt_s
        return self._t

    def sleep_until(self, t_s: float) -> None:
        self._t = max(self._t, t_s)


TIME_SCALE_ENV = "MOWER_TIME_SCALE"


def time_scale_from_env(environ: dict[str, str] | None = None) -> float:
    """The time dilation factor K shared by mower-ctl and mower-sim (``MOWER_TIME_SCALE``).

    K = 1 is real time. With K > 1 one second of controller and simulator time lasts K wall
    seconds: every rate, timeout and heartbeat (all expressed in this time) is K times slower
    on the wall clock, for hosts that are K times slower (software-emulated HIL guests).
    """
    env = os.environ if environ is None else environ
    text = env.get(TIME_SCALE_ENV, "").strip()
    if not text:
        return 1.0
    try:
        k = float(text)
    except ValueError:
        raise ValueError(f"{TIME_SCALE_ENV}: must be a number >= 1 (got {text!r})") from None
    if not (math.isfinite(k) and 1.0 <= k <= 1000.0):
        raise ValueError(f"{TIME_SCALE_ENV}: must be a number in [1, 1000] (got {text!r})")
    return k


class ScaledClock:
    """``time.monotonic() / K``: the dilated real-time clock (K = 1 is MonotonicClock)."""

    def __init__(self, scale: float = 1.0):
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError("scale must be a positive finite number")
        self.scale = float(scale)

    def now(self) -> float:
        return time.monotonic() / self.scale

    def sleep_until(self, t_s: float) -> None:
        dt = t_s * self.scale - time.monotonic()
        if dt > 0:
            time.sleep(dt)


def realtime_clock() -> MonotonicClock | ScaledClock:
    """The vehicle's clock: MonotonicClock, or ScaledClock when MOWER_TIME_SCALE != 1."""
    k = time_scale_from_env()
    return MonotonicClock() if k == 1.0 else ScaledClock(k)

"""Clocks: the vehicle's monotonic clock and the simulator's stepped clock."""

from __future__ import annotations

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

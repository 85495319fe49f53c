"""The fixed-rate loop: a task table with rates and time budgets, absolute deadlines,
overrun statistics, and a plain ``tick(now)`` that a simulator can step (docs/architecture.md).

One thread. Each task runs when its absolute deadline is due (``next += period``), so rates
do not drift; a task that runs longer than its budget counts an overrun. ``run`` paces the
ticks on a clock for the vehicle; lockstep tests call ``tick`` themselves.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

OVERRUN_LOG = 256  # the loop times of each task's latest overruns, kept for the summary


@dataclass
class TaskStats:
    runs: int = 0
    overruns: int = 0
    skipped: int = 0  # deadlines missed by more than one period (caught up, not replayed)
    last_s: float = 0.0
    max_s: float = 0.0
    cpu_s: float = 0.0  # CPU time of the loop's thread in the task (not the GIL or host waits)
    durations_s: deque = field(default_factory=lambda: deque(maxlen=2048))
    overrun_at_s: deque = field(default_factory=lambda: deque(maxlen=OVERRUN_LOG))
    overrun_s: deque = field(default_factory=lambda: deque(maxlen=OVERRUN_LOG))  # how long each


@dataclass
class Task:
    name: str
    period_s: float
    budget_s: float
    fn: Callable[[float], None]
    next_due_s: float | None = None
    stats: TaskStats = field(default_factory=TaskStats)


class Loop:
    """Runs due tasks each tick, in table order (drain, fuse, plan, control, gate, send)."""

    def __init__(
        self,
        period_s: float,
        tasks: list[Task],
        timer: Callable[[], float] = time.perf_counter,
        cpu_timer: Callable[[], float] = time.thread_time,
        after_each: Callable[[], None] | None = None,
        after_tick: Callable[[], None] | None = None,
    ):
        if period_s <= 0:
            raise ValueError("period_s must be > 0")
        self.period_s = period_s
        self.tasks = tasks
        self.after_each = after_each  # after every task that ran (the drives' keep-alive)
        self.after_tick = after_tick  # once the tick's tasks ran (the frame is complete)
        self._timer = timer
        self._cpu_timer = cpu_timer
        self.ticks = 0
        self.tick_jitter_s: deque = deque(maxlen=8192)
        self._next_tick_s: float | None = None
        self.last_tick_s: float | None = None

    def task(self, name: str) -> Task:
        return next(t for t in self.tasks if t.name == name)

    def tick(self, now: float) -> None:
        """Run every task that is due at ``now``."""
        self.ticks += 1
        self.last_tick_s = now
        for t in self.tasks:
            if t.next_due_s is None:
                t.next_due_s = now
            if now + 1e-9 < t.next_due_s:
                continue
            c0, t0 = self._cpu_timer(), self._timer()
            t.fn(now)
            dt = self._timer() - t0
            st = t.stats
            st.cpu_s += self._cpu_timer() - c0
            st.runs += 1
            st.last_s = dt
            st.max_s = max(st.max_s, dt)
            st.durations_s.append(dt)
            if dt > t.budget_s:
                st.overruns += 1
                st.overrun_at_s.append(now)
                st.overrun_s.append(dt)
            if self.after_each is not None:
                self.after_each()
            t.next_due_s += t.period_s
            if t.next_due_s <= now:  # fell more than a period behind: catch up, count
                missed = int((now - t.next_due_s) // t.period_s) + 1
                st.skipped += missed
                t.next_due_s += missed * t.period_s
        if self.after_tick is not None:
            self.after_tick()

    def run(self, clock, should_stop: Callable[[], bool]) -> None:
        """Pace ticks at ``period_s`` with absolute deadlines until ``should_stop()``."""
        next_s = clock.now()
        while not should_stop():
            now = clock.now()
            self.tick_jitter_s.append(now - next_s)
            self.tick(now)
            next_s += self.period_s
            if clock.now() > next_s + self.period_s:  # badly late: resynchronize
                next_s = clock.now()
            clock.sleep_until(next_s)

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for t in self.tasks:
            d = sorted(t.stats.durations_s)
            p99 = d[int(0.99 * (len(d) - 1))] if d else 0.0
            out[t.name] = {
                "runs": t.stats.runs,
                "overruns": t.stats.overruns,
                "skipped": t.stats.skipped,
                "max_ms": 1e3 * t.stats.max_s,
                "p99_ms": 1e3 * p99,
                "budget_ms": 1e3 * t.budget_s,
                "cpu_s": t.stats.cpu_s,
                "overrun_at_s": [round(x, 3) for x in t.stats.overrun_at_s],
                "overrun_ms": [round(1e3 * x, 2) for x in t.stats.overrun_s],
            }
        return out

"""Heartbeat supervision, both ends (CiA 301 7.2.8.3.2.2; pure: the caller gives the time).

- :class:`HeartbeatProducer`: when the next heartbeat of a producer is due (the controller's
  own, sent by the drive set; a drive's, object 0x1017, sent by an emulated drive). After a
  late call the missed ones are not made up in a burst: one goes out, the next is due at the
  following call, and the period runs on from there.
- :class:`HeartbeatWatch`: a consumer's view of one producer (the drive set watching each
  drive; an emulated drive watching the controller, object 0x1016): when it was last heard,
  and whether it has been silent for longer than the timeout;
- :func:`consumer_value` / :func:`consumer_fields`: the entry of 0x1016 that says whose
  heartbeat a drive watches and its timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class HeartbeatProducer:
    """The schedule of one producer's heartbeat, ``period_s`` apart while it is on."""

    period_s: float
    on: bool = False
    next_s: float = 0.0

    def start(self, first_s: float) -> None:
        """Produce from now on, the first heartbeat at ``first_s``."""
        self.on, self.next_s = True, first_s

    def stop(self) -> None:
        self.on = False

    def due(self, now: float) -> bool:
        """True when a heartbeat is to go out at ``now`` (and schedule the next one)."""
        if not self.on or now < self.next_s:
            return False
        self.next_s = max(self.next_s + self.period_s, now)
        return True


@dataclass
class HeartbeatWatch:
    """A consumer's supervision of one producer with a timeout of ``timeout_s``."""

    timeout_s: float
    last_s: float | None = None  # when the last heartbeat was heard
    lost: bool = False
    lost_at_s: float | None = None

    def heard(self, now: float) -> bool:
        """A heartbeat arrived at ``now``; True when it ends a loss."""
        self.last_s = now
        if self.lost:
            self.lost = False
            return True
        return False

    def expired(self, now: float, since_s: float | None = None) -> bool:
        """True once, at the first ``now`` more than the timeout after the last heartbeat
        (after ``since_s`` when none was heard yet; without either nothing is watched)."""
        if self.lost:
            return False
        ref = self.last_s if self.last_s is not None else since_s
        if ref is None or not now - ref > self.timeout_s:
            return False
        self.lost, self.lost_at_s = True, now
        return True

    def age_s(self, now: float) -> float:
        """Time since the last heartbeat (infinite when none was heard)."""
        return now - self.last_s if self.last_s is not None else math.inf


def consumer_value(producer_id: int, timeout_ms: int) -> int:
    """The 0x1016 entry that watches node ``producer_id`` with ``timeout_ms`` (0: off)."""
    if not 0 <= timeout_ms <= 0xFFFF:
        raise ValueError(f"consumer heartbeat time must be 0..65535 ms (got {timeout_ms})")
    return ((producer_id & 0x7F) << 16) | timeout_ms


def consumer_fields(value: int) -> tuple[int, int]:
    """``(producer_id, timeout_ms)`` of a 0x1016 entry."""
    return (value >> 16) & 0x7F, value & 0xFFFF

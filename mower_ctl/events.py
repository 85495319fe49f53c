"""Event lines: each change of the supervisor's state, of its reasons and of the GNSS fix
type, logged once at the tick it happens (the journal, ``--sim``'s output), and the words
the status line uses for them.

A status line comes once a second; what happens between two (a GNSS stop of 3 s, a pause
that clears at once) shows only here. One line a tick at most, e.g.::

    event t 10.52 s: RUNNING -> PAUSED; +gnss_lost
    event t 13.74 s: fix no fix -> RTK fixed; -gnss_lost

Its level says how bad it is (``journalctl -p warning`` shows the bad ones): error on entering
FAULT; warning when a reason appears that is a problem (a sensor lost, an obstacle, a drive)
or the fix gets worse; info otherwise (a reason cleared, the operator's pause, the mission
complete, the fix better).
"""

from __future__ import annotations

import logging

from mower_ctl.safety import Decision, Reason, State

# GGA quality -> the fix type in words (NMEA 0183 GGA field 6)
FIX_TYPES = {
    0: "no fix",
    1: "GPS",
    2: "DGPS",
    3: "PPS",
    4: "RTK fixed",
    5: "RTK float",
    6: "dead reckoning",
    7: "manual",
    8: "simulation",
}
# better fixes first: a change down this list is worse
FIX_RANK = (4, 5, 2, 3, 1, 6, 8, 7, 0)
# reasons that are somebody's decision, not a problem
NOT_A_PROBLEM = frozenset(
    {
        Reason.INIT,
        Reason.MISSION_COMPLETE,
        Reason.OPERATOR_PAUSE,
        Reason.OPERATOR_STOP,
        Reason.OPERATOR_ABORT,
        Reason.SIGTERM,
        Reason.SIGINT,
    }
)


def fix_type(quality: int | None) -> str:
    """The fix type in words: ``RTK fixed``, ``no fix``; ``-`` before any fix."""
    if quality is None:
        return "-"
    return FIX_TYPES.get(quality, f"quality {quality}")


def _rank(quality: int) -> int:
    return FIX_RANK.index(quality) if quality in FIX_RANK else len(FIX_RANK)


class EventLog:
    """What changed since the last tick, as one line with its level (or nothing)."""

    def __init__(self) -> None:
        self._state: State | None = None
        self._reasons: tuple[Reason, ...] = ()
        self._quality: int | None = None

    def update(
        self, now_s: float, decision: Decision, quality: int | None
    ) -> tuple[int, str] | None:
        """The tick's event (level, text), or None when nothing changed."""
        parts: list[str] = []
        level = logging.INFO
        if self._state is not None and decision.state is not self._state:
            parts.append(f"{self._state.value} -> {decision.state.value}")
            if decision.state is State.FAULT:
                level = logging.ERROR
        if quality is not None and self._quality is not None and quality != self._quality:
            parts.append(f"fix {fix_type(self._quality)} -> {fix_type(quality)}")
            if _rank(quality) > _rank(self._quality):
                level = max(level, logging.WARNING)
        added = [r for r in decision.reasons if r not in self._reasons]
        cleared = [r for r in self._reasons if r not in decision.reasons]
        if added:
            words = ",".join(r.value for r in added)
            if Reason.DRIVE_FAULT in added and decision.detail:
                words += f" ({','.join(decision.detail)})"
            parts.append("+" + words)
            if any(r not in NOT_A_PROBLEM for r in added):
                level = max(level, logging.WARNING)
        if cleared:
            parts.append("-" + ",".join(r.value for r in cleared))
        first = self._state is None
        self._state, self._reasons = decision.state, decision.reasons
        self._quality = quality if quality is not None else self._quality
        if first or not parts:
            return None
        return level, f"event t {now_s:.2f} s: " + "; ".join(parts)

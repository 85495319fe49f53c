"""A raw tap: what one transport read or wrote, as it was, with the loop's times.

A driver holds ``tap = None`` and checks it once per read: while no recorder is attached a
tap costs one comparison and no copy. A recorder attaches one (``driver.tap = Tap()``); the
driver then appends ``(stamp_s, payload...)`` tuples (bytes objects it already has, or a copy
of a reused buffer), and the tick takes them once (``take``) into its frame.
"""

from __future__ import annotations


class Tap:
    __slots__ = ("items",)

    def __init__(self) -> None:
        self.items: list[tuple] = []

    def append(self, item: tuple) -> None:
        self.items.append(item)

    def take(self) -> tuple[tuple, ...]:
        """What was appended since the last take, in order."""
        if not self.items:
            return ()
        out = tuple(self.items)
        self.items.clear()
        return out

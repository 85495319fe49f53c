"""A compact record of one row per simulation step: typed columns in numpy chunks.

A list of tuples of Python floats costs about 100 bytes per number; the simulator records
several numbers 50 times a simulated second, for hours. ``Columns`` keeps the rows in
preallocated chunks of a structured dtype (8 bytes a float64, 1 a bool), so the memory is
the data plus at most one chunk, and it grows by whole chunks, never by copying what is
already recorded.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

CHUNK_ROWS = 4096


class Columns:
    """Rows of named, typed fields: ``append(*values)``; ``column(name)``; iteration gives
    the rows as tuples of Python values (floats, ints, bools)."""

    def __init__(self, fields: list[tuple[str, str]], chunk_rows: int = CHUNK_ROWS):
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1 (got {chunk_rows})")
        self.dtype = np.dtype(fields)
        self.chunk_rows = chunk_rows
        self._full: list[np.ndarray] = []
        self._chunk = np.empty(chunk_rows, self.dtype)
        self._n = 0  # rows used in the current chunk

    def append(self, *values: object) -> None:
        if self._n == self.chunk_rows:
            self._full.append(self._chunk)
            self._chunk = np.empty(self.chunk_rows, self.dtype)
            self._n = 0
        self._chunk[self._n] = values
        self._n += 1

    def __len__(self) -> int:
        return len(self._full) * self.chunk_rows + self._n

    def _parts(self) -> list[np.ndarray]:
        return [*self._full, self._chunk[: self._n]]

    def column(self, name: str) -> np.ndarray:
        """One field over every row, as a new 1-D array."""
        return np.concatenate([p[name] for p in self._parts()])

    def __iter__(self) -> Iterator[tuple]:
        for part in self._parts():
            yield from part.tolist()

    @property
    def nbytes(self) -> int:
        """Bytes held, the unused end of the current chunk included."""
        return (len(self._full) + 1) * self.chunk_rows * self.dtype.itemsize

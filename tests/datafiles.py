"""The real captures the tests read: ``tests/data/`` (each folder's SOURCE.md says where every
file comes from and under which licence). A missing file fails the test that needs it; it
never skips in silence."""

from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent / "data"
LIDAR_DIR = DATA_DIR / "lidar"
NMEA_DIR = DATA_DIR / "nmea"


def data_file(*parts: str) -> Path:
    """The path of a capture under tests/data; FileNotFoundError names it when it is absent."""
    path = DATA_DIR.joinpath(*parts)
    if not path.is_file():
        raise FileNotFoundError(f"test data missing: {path} (see {path.parent / 'SOURCE.md'})")
    return path
